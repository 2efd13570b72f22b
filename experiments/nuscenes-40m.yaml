# Paper appendix (tables/40m_nuscenes.tex): table1's self-supervised models evaluated up to
# 40 m on the nuScenes validation set.
id: nuscenes-40m
title: Self-supervised methods up to 40 m on the nuScenes validation set
latex_label: table:40m_nuscenes
dataset: nuscenes
split: val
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
  - {group: day-rain, metric: abs_rel}
  - {group: day-rain, metric: sq_rel}
  - {group: day-rain, metric: rmse}
  - {group: day-rain, metric: a1}
rows:
  - name: "md2 (d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1095, 0.796, 3.535, 88.89, 0.2401, 1.640, 5.842, 60.40, 0.1405, 1.083, 4.259, 82.64]
  - name: "b.line (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1131, 0.932, 3.624, 89.46, 0.2118, 1.816, 6.476, 63.47, 0.1333, 1.200, 4.397, 83.66]
  - name: "AD (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1306, 1.074, 3.866, 86.95, 0.1907, 1.670, 5.414, 73.24, 0.1329, 1.083, 4.332, 83.54]
  - name: "DD (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1173, 0.877, 3.592, 88.22, 0.1672, 1.322, 5.025, 75.50, 0.1190, 0.927, 4.036, 85.37]
