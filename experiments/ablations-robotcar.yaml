# Paper appendix (tables/ablations_main_robotcar.tex): configurations of the method on the
# RobotCar test set (50 m). "w/o test time norm." is the md4all-DD model evaluated without
# time-dependent normalisation; "w/ LiDAR scaling" is per-image median scaling (pp_med).
id: ablations-robotcar
title: Configurations of the method on the RobotCar test set (50 m)
latex_label: table:ablation_robotcar
dataset: robotcar
split: test
cap: 50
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
    paper: [0.1196, 0.670, 3.164, 86.38, 0.3029, 1.724, 5.038, 45.88]
  - name: "WSGD (a: dn)"
    paper_only: other work (Vankadari et al., CVPR 2023)
    paper: [0.1760, 1.603, 6.036, 75.00, 0.1740, 1.637, 6.302, 75.40]
  - name: "baseline (d)"
    run: robotcar/baseline
    train: [ablation=robotcar_baseline]
    paper: [0.1209, 0.723, 3.335, 86.61, 0.3909, 3.547, 8.227, 22.51]
  - name: "md4all-AD (dT(n))"
    run: robotcar/AD
    train: [ablation=robotcar_AD]
    paper: [0.1113, 0.707, 3.248, 88.02, 0.1223, 0.851, 3.723, 85.77]
  - name: "md4all-DD (dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    paper: [0.1128, 0.648, 3.206, 87.13, 0.1219, 0.784, 3.604, 84.86]
  - name: "md4all-DD w/o test time norm. (dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    eval:
      variant: no-daytime-norm
      overrides: ["eval.normalization={mode:dataset}"]
    paper: [0.1129, 0.640, 3.190, 87.02, 0.1256, 0.824, 3.703, 83.87]
  - name: "md4all-AD w/ LiDAR scaling (dT(n))"
    run: robotcar/AD
    train: [ablation=robotcar_AD]
    mode: pp_med
    paper: [0.1192, 0.747, 3.184, 86.81, 0.1275, 0.834, 3.641, 86.15]
  - name: "md4all-DD w/ LiDAR scaling (dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    mode: pp_med
    paper: [0.1133, 0.642, 3.052, 87.45, 0.1230, 0.739, 3.439, 86.41]
