# Paper Table 3 (tables/GANs.tex): md4all-DD trained with translations of different GANs,
# absRel on the RobotCar test set (50 m). The translations must exist first (see the ablation
# files). The ForkGAN row is the same recipe as table2's md4all-DD.
id: table3
title: Robustness of md4all-DD to the GAN translations (RobotCar test, 50 m, absRel)
latex_label: table:GANs
dataset: robotcar
split: test
cap: 50
mode: pp
columns:
  - {group: all, metric: abs_rel}
  - {group: day-clear, metric: abs_rel}
  - {group: night, metric: abs_rel}
rows:
  - name: "md4all-DD w/ CycleGAN"
    run: robotcar/gan_cyclegan
    train: [ablation=gan_cyclegan]
    teacher: robotcar/baseline
    paper: [0.1244, 0.1159, 0.1328]
  - name: "md4all-DD w/ ForkGAN"
    run: robotcar/gan_forkgan
    train: [ablation=gan_forkgan]
    teacher: robotcar/baseline
    paper: [0.1174, 0.1128, 0.1219]
  - name: "md4all-DD w/ degraded ForkGAN"
    run: robotcar/gan_degraded_forkgan
    train: [ablation=gan_degraded_forkgan]
    teacher: robotcar/baseline
    paper: [0.1213, 0.1159, 0.1266]
