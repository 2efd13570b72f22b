# Paper appendix (tables/60m_robotcar.tex): table2's models up to 60 m on the RobotCar
# test set.
id: robotcar-60m
title: Self-supervised methods up to 60 m on the RobotCar test set
latex_label: table:60m_robotcar
dataset: robotcar
split: test
cap: 60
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
    paper: [0.1201, 0.698, 3.215, 86.38, 0.3029, 1.728, 5.045, 45.88]
  - name: "baseline (d)"
    run: robotcar/baseline
    train: [ablation=robotcar_baseline]
    paper: [0.1213, 0.746, 3.382, 86.61, 0.3909, 3.548, 8.228, 22.51]
  - name: "md4all-AD (dT(n))"
    run: robotcar/AD
    train: [ablation=robotcar_AD]
    paper: [0.1116, 0.731, 3.291, 88.02, 0.1231, 0.903, 3.812, 85.76]
  - name: "md4all-DD (dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    paper: [0.1130, 0.661, 3.234, 87.13, 0.1225, 0.824, 3.664, 84.86]
