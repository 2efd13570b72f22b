# Paper appendix (tables/ext_60m_nuscenes.tex): all conditions combined and night-rain,
# up to 60 m on the nuScenes validation set (complements nuscenes-60m).
id: nuscenes-60m-extended
title: All conditions and night-rain up to 60 m on the nuScenes validation set
latex_label: table:ext_60m_nuscenes
dataset: nuscenes
split: val
cap: 60
mode: pp
columns:
  - {group: all, metric: abs_rel}
  - {group: all, metric: sq_rel}
  - {group: all, metric: rmse}
  - {group: all, metric: a1}
  - {group: night-rain, metric: abs_rel}
  - {group: night-rain, metric: sq_rel}
  - {group: night-rain, metric: rmse}
  - {group: night-rain, metric: a1}
rows:
  - name: "md2 (d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1483, 1.558, 5.886, 81.76, 0.3086, 2.782, 8.790, 47.76]
  - name: "b.line (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1423, 1.698, 5.966, 83.15, 0.2648, 3.130, 9.858, 54.09]
  - name: "AD (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1536, 1.827, 6.057, 82.16, 0.2402, 2.983, 8.233, 65.79]
  - name: "DD (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1371, 1.487, 5.658, 83.74, 0.2101, 2.368, 7.661, 68.58]
