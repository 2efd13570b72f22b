# Paper appendix (tables/40m_robotcar.tex): table2's models up to 40 m on the RobotCar
# test set.
id: robotcar-40m
title: Self-supervised methods up to 40 m on the RobotCar test set
latex_label: table:40m_robotcar
dataset: robotcar
split: test
cap: 40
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
    paper: [0.1181, 0.614, 3.034, 86.51, 0.3022, 1.702, 4.984, 45.97]
  - name: "baseline (d)"
    run: robotcar/baseline
    train: [ablation=robotcar_baseline]
    paper: [0.1198, 0.678, 3.229, 86.69, 0.3908, 3.541, 8.206, 22.52]
  - name: "md4all-AD (dT(n))"
    run: robotcar/AD
    train: [ablation=robotcar_AD]
    paper: [0.1099, 0.650, 3.130, 88.10, 0.1203, 0.762, 3.531, 85.87]
  - name: "md4all-DD (dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    paper: [0.1120, 0.618, 3.125, 87.18, 0.1206, 0.723, 3.479, 84.92]
