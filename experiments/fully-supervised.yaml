# Paper appendix (tables/fully-sup_nuscenes.tex): LiDAR-supervised AdaBins with and without
# md4all-AD on the nuScenes validation set (80 m).
id: fully-supervised
title: LiDAR-supervised methods on the nuScenes validation set (80 m)
latex_label: table:fully-sup_nuscenes
dataset: nuscenes
split: val
cap: 80
mode: pp
columns:
  - {group: day-clear, metric: abs_rel}
  - {group: day-clear, metric: rmse}
  - {group: day-clear, metric: a1}
  - {group: night, metric: abs_rel}
  - {group: night, metric: rmse}
  - {group: night, metric: a1}
  - {group: day-rain, metric: abs_rel}
  - {group: day-rain, metric: rmse}
  - {group: day-rain, metric: a1}
rows:
  - name: "AdaBins (a: dnr)"
    run: nuscenes/sup_all
    train: [ablation=sup_all]
    paper: [0.1384, 5.582, 81.31, 0.2296, 7.344, 63.95, 0.1726, 6.267, 76.01]
  - name: "AdaBins (d)"
    run: nuscenes/sup_day
    train: [ablation=sup_day]
    paper: [0.1138, 4.805, 87.98, 0.3336, 14.002, 45.77, 0.1540, 6.119, 81.20]
  - name: "md4all-AD, rain (dT(r))"
    run: nuscenes/sup_ad_dTr
    train: [ablation=sup_ad_dTr]
    paper: [0.1052, 4.621, 89.58, 0.2644, 10.749, 55.51, 0.1380, 6.030, 83.32]
  - name: "md4all-AD, all (dnT(r))"
    run: nuscenes/sup_ad_dnTr
    train: [ablation=sup_ad_dnTr]
    paper: [0.1206, 4.806, 88.03, 0.1821, 6.372, 75.33, 0.1562, 5.903, 82.82]
