# Paper appendix (tables/distributions.tex): md4all-DD on RobotCar with different day/night
# training distributions (x), test set, 50 m. 50d-50n is table2's md4all-DD model (x = 50 %,
# the same recipe as ablation=dist_50d50n).
id: distributions
title: Day/night training distributions of md4all-DD (RobotCar test, 50 m)
latex_label: table:distributions
dataset: robotcar
split: test
cap: 50
mode: pp
columns:
  - {group: all, metric: abs_rel}
  - {group: all, metric: a1}
  - {group: day-clear, metric: abs_rel}
  - {group: day-clear, metric: a1}
  - {group: night, metric: abs_rel}
  - {group: night, metric: a1}
rows:
  - name: "md2 (d)"
    run: robotcar/md2
    train: [method=md2]
    mode: pp_med
    paper: [0.2122, 65.92, 0.1196, 86.38, 0.3029, 45.88]
  - name: "70d - 30n"
    run: robotcar/dist_70d30n
    train: [ablation=dist_70d30n]
    teacher: robotcar/baseline
    paper: [0.1189, 86.39, 0.1138, 87.80, 0.1239, 85.01]
  - name: "50d - 50n"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    paper: [0.1174, 85.99, 0.1128, 87.13, 0.1219, 84.86]
  - name: "30d - 70n"
    run: robotcar/dist_30d70n
    train: [ablation=dist_30d70n]
    teacher: robotcar/baseline
    paper: [0.1221, 85.86, 0.1168, 87.16, 0.1273, 84.59]
