# Paper appendix (tables/ext_40m_nuscenes.tex): all conditions combined and night-rain,
# up to 40 m on the nuScenes validation set (complements nuscenes-40m).
id: nuscenes-40m-extended
title: All conditions and night-rain up to 40 m on the nuScenes validation set
latex_label: table:ext_40m_nuscenes
dataset: nuscenes
split: val
cap: 40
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
    paper: [0.1276, 0.926, 3.882, 85.04, 0.2768, 2.020, 6.604, 53.26]
  - name: "b.line (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1262, 1.063, 4.034, 85.93, 0.2466, 2.301, 7.440, 57.13]
  - name: "AD (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1369, 1.135, 4.096, 85.03, 0.2184, 2.064, 6.066, 68.96]
  - name: "DD (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1225, 0.930, 3.807, 86.49, 0.1925, 1.653, 5.661, 71.38]
