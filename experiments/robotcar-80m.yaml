# Paper appendix (tables/80m_robotcar.tex): table2's models up to 80 m on the RobotCar
# test set.
id: robotcar-80m
title: Self-supervised methods up to 80 m on the RobotCar test set
latex_label: table:80m_robotcar
dataset: robotcar
split: test
cap: 80
mode: pp
columns:
  - {group: day-clear, metric: abs_rel}
  - {group: day-clear, metric: sq_rel}
  - {group: day-clear, metric: rmse}
  - {group: day-clear, metric: a1}
  - {group: night, metric: abs_rel}
  - {group: night, metric: sq_rel}
  - {group: night, metric: rmse}
  - {group: night, metric: a1}
rows:
  - name: "Monodepth2 (d)"
    run: robotcar/md2
    train: [method=md2]
    mode: pp_med
    paper: [0.1203, 0.718, 3.245, 86.38, 0.3030, 1.729, 5.046, 45.88]
  - name: "baseline (d)"
    run: robotcar/baseline
    train: [ablation=robotcar_baseline]
    paper: [0.1214, 0.759, 3.404, 86.61, 0.3909, 3.548, 8.228, 22.51]
  - name: "md4all-AD (dT(n))"
    run: robotcar/AD
    train: [ablation=robotcar_AD]
    paper: [0.1118, 0.742, 3.308, 88.02, 0.1236, 0.952, 3.880, 85.76]
  - name: "md4all-DD (dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    paper: [0.1131, 0.666, 3.243, 87.13, 0.1229, 0.865, 3.713, 84.86]
