# Paper appendix (tables/test_nuscenes.tex): the nuScenes test set, all conditions, up to 40,
# 60 and 80 m. "Time-dependent normalization was not applied": the daytime-normalised models
# (AD, DD) are evaluated with eval.normalization={mode:dataset}.
id: nuscenes-test
title: The nuScenes test set, all conditions, up to 40 / 60 / 80 m
latex_label: table:test_nuscenes
dataset: nuscenes
split: test
cap: 80
mode: pp
columns:
  - {group: all, metric: abs_rel, cap: 40}
  - {group: all, metric: sq_rel, cap: 40}
  - {group: all, metric: rmse, cap: 40}
  - {group: all, metric: a1, cap: 40}
  - {group: all, metric: abs_rel, cap: 60}
  - {group: all, metric: sq_rel, cap: 60}
  - {group: all, metric: rmse, cap: 60}
  - {group: all, metric: a1, cap: 60}
  - {group: all, metric: abs_rel, cap: 80}
  - {group: all, metric: sq_rel, cap: 80}
  - {group: all, metric: rmse, cap: 80}
  - {group: all, metric: a1, cap: 80}
rows:
  - name: "md2 (d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1162, 0.811, 3.701, 87.59, 0.1376, 1.364, 5.650, 84.08, 0.1465, 1.755, 6.941, 82.69]
  - name: "RNW (dn)"
    paper_only: other work (Wang et al., ICCV 2021)
    paper: [0.2500, 2.237, 6.114, 62.63, 0.2781, 3.420, 9.222, 57.50, 0.2900, 4.169, 11.289, 55.56]
  - name: "b.line (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1126, 0.840, 3.827, 87.17, 0.1275, 1.364, 5.747, 84.33, 0.1332, 1.679, 6.938, 83.22]
  - name: "AD (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    eval:
      variant: no-daytime-norm
      overrides: ["eval.normalization={mode:dataset}"]
    paper: [0.1214, 0.881, 3.851, 86.99, 0.1353, 1.387, 5.731, 84.14, 0.1409, 1.691, 6.915, 83.00]
  - name: "DD (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    eval:
      variant: no-daytime-norm
      overrides: ["eval.normalization={mode:dataset}"]
    paper: [0.1090, 0.757, 3.606, 88.29, 0.1221, 1.204, 5.418, 85.57, 0.1277, 1.503, 6.607, 84.46]
  - name: "AdaBins (a)"
    run: nuscenes/sup_all
    train: [ablation=sup_all]
    paper: [0.1434, 0.617, 3.233, 83.09, 0.1494, 0.852, 4.689, 80.67, 0.1532, 1.055, 5.849, 79.62]
  - name: "md4all-AD sup. (dnT(r))"
    run: nuscenes/sup_ad_dnTr
    train: [ablation=sup_ad_dnTr]
    paper: [0.1182, 0.641, 3.279, 89.40, 0.1221, 0.785, 4.293, 87.98, 0.1240, 0.887, 5.021, 87.33]
