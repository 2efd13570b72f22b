# Paper Table 2 (tables/main_robotcar.tex): self-supervised methods on the RobotCar test set,
# GT up to 50 m. RobotCar "day" is the day-clear group, "night" the night group.
id: table2
title: Self-supervised methods on the RobotCar test set (50 m)
latex_label: table:main_robotcar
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
  - name: "Monodepth2 (M*, d)"
    run: robotcar/md2
    train: [method=md2]
    mode: pp_med
    paper: [0.1196, 0.670, 3.164, 86.38, 0.3029, 1.724, 5.038, 45.88]
  - name: "DeFeatNet (M*, a: dn)"
    paper_only: other work (Spencer et al., CVPR 2020), numbers from WSGD
    paper: [0.2470, 2.980, 7.884, 65.00, 0.3340, 4.589, 8.606, 58.60]
  - name: "ADIDS (M*, a: dn)"
    paper_only: other work (Liu et al., ICCV 2021), numbers from WSGD
    paper: [0.2390, 2.089, 6.743, 61.40, 0.2870, 2.569, 7.985, 49.00]
  - name: "RNW (M*, a: dn)"
    paper_only: other work (Wang et al., ICCV 2021), numbers from WSGD
    paper: [0.2970, 2.608, 7.996, 43.10, 0.1850, 1.710, 6.549, 73.30]
  - name: "WSGD (M*, a: dn)"
    paper_only: other work (Vankadari et al., CVPR 2023)
    paper: [0.1760, 1.603, 6.036, 75.00, 0.1740, 1.637, 6.302, 75.40]
  - name: "baseline (Mv, d)"
    run: robotcar/baseline
    train: [ablation=robotcar_baseline]
    paper: [0.1209, 0.723, 3.335, 86.61, 0.3909, 3.547, 8.227, 22.51]
  - name: "md4all-DD (Mv, dT(n))"
    run: robotcar/DD
    train: [ablation=robotcar_DD]
    teacher: robotcar/baseline
    paper: [0.1128, 0.648, 3.206, 87.13, 0.1219, 0.784, 3.604, 84.86]
