# Paper appendix (tables/60m_nuscenes.tex): table1's self-supervised models evaluated up to
# 60 m on the nuScenes validation set.
id: nuscenes-60m
title: Self-supervised methods up to 60 m on the nuScenes validation set
latex_label: table:60m_nuscenes
dataset: nuscenes
split: val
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
  - {group: day-rain, metric: abs_rel}
  - {group: day-rain, metric: sq_rel}
  - {group: day-rain, metric: rmse}
  - {group: day-rain, metric: a1}
rows:
  - name: "md2 (d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1283, 1.387, 5.447, 86.15, 0.2739, 2.469, 8.444, 53.40, 0.1623, 1.779, 6.312, 79.23]
  - name: "b.line (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1279, 1.522, 5.422, 86.91, 0.2348, 2.779, 9.502, 59.28, 0.1506, 1.833, 6.267, 80.73]
  - name: "AD (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1461, 1.745, 5.744, 84.23, 0.2113, 2.526, 7.789, 69.92, 0.1519, 1.774, 6.421, 80.28]
  - name: "DD (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1310, 1.419, 5.364, 85.65, 0.1859, 2.029, 7.377, 72.10, 0.1347, 1.463, 5.938, 82.24]
