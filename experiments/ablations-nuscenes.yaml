# Paper appendix (tables/ablations_main_nuscenes.tex): ablation study of the self-supervised
# method on the nuScenes validation set (80 m). A15 is the A14 (DDa) model evaluated without
# time-dependent normalisation (what ablation=A15 sets at test time), not a second training.
id: ablations-nuscenes
title: Ablations of the self-supervised method on the nuScenes validation set (80 m)
latex_label: table:ablations_main_nuscenes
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
  - name: "A0 md2, all (a: dnr)"
    run: nuscenes/A0
    train: [ablation=A0]
    mode: pp_med
    paper: [0.1477, 6.771, 85.25, 2.3332, 32.940, 10.54, 0.4114, 9.442, 60.58]
  - name: "A1 md2, n real (dn)"
    run: nuscenes/A1
    train: [ablation=A1]
    mode: pp_med
    paper: [0.1345, 6.575, 85.47, 2.4536, 34.295, 11.71, 0.1753, 7.701, 77.13]
  - name: "A2 md2, n transl. 15% (dT(n))"
    run: nuscenes/A2
    train: [ablation=A2]
    mode: pp_med
    paper: [0.1390, 6.670, 85.36, 0.2655, 9.892, 54.44, 0.1861, 7.800, 76.28]
  - name: "A3 md2, day-c only (d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1374, 6.692, 85.00, 0.2828, 9.729, 51.83, 0.1727, 7.743, 77.57]
  - name: "A4 + v.-sup = b.line (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1333, 6.459, 85.88, 0.2419, 10.922, 58.17, 0.1572, 7.453, 79.49]
  - name: "A5 + noise, L clean (d)"
    run: nuscenes/A5
    train: [ablation=A5]
    paper: [0.1428, 6.609, 84.43, 0.2256, 9.672, 63.50, 0.1592, 7.619, 78.95]
  - name: "A6 + all n transl. (dT(n))"
    run: nuscenes/A6
    train: [ablation=A6]
    paper: [0.1624, 7.042, 80.50, 0.2214, 9.092, 67.01, 0.1752, 8.272, 76.41]
  - name: "A7 - pose transl. (dT(n))"
    run: nuscenes/A7
    train: [ablation=A7]
    paper: [0.1597, 7.143, 81.37, 0.2184, 8.754, 66.90, 0.1689, 8.210, 77.23]
  - name: "ADn (A8) + day loss only (dT(n))"
    run: nuscenes/A8
    train: [ablation=A8]
    paper: [0.1433, 6.954, 83.27, 0.2230, 9.001, 68.63, 0.1545, 7.915, 78.36]
  - name: "A9 - time norm. (dT(n))"
    run: nuscenes/A9
    train: [ablation=A9]
    paper: [0.1554, 6.949, 81.66, 0.2121, 8.502, 67.43, 0.1627, 7.797, 77.62]
  - name: "ADa (A10) ADn + r transl. (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1523, 6.853, 83.11, 0.2187, 9.003, 68.84, 0.1601, 7.832, 78.97]
  - name: "A11 + day distill. (dT(nr))"
    run: nuscenes/A11
    train: [ablation=A11]
    teacher: nuscenes/A4
    paper: [0.1387, 6.621, 84.11, 0.1960, 8.595, 70.08, 0.1444, 7.355, 80.20]
  - name: "DDn (A12) ADn + distill. (dT(n))"
    run: nuscenes/A12
    train: [ablation=A12]
    teacher: nuscenes/A4
    paper: [0.1302, 6.373, 85.02, 0.1959, 8.471, 70.14, 0.1429, 7.312, 79.60]
  - name: "DDr (A13) r distill. (dT(r))"
    run: nuscenes/A13
    train: [ablation=A13]
    teacher: nuscenes/A4
    paper: [0.1323, 6.437, 85.18, 0.2502, 11.847, 57.02, 0.1364, 7.100, 81.37]
  - name: "DDa (A14) ADa + distill. (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1366, 6.452, 84.61, 0.1921, 8.507, 71.07, 0.1414, 7.228, 80.98]
  - name: "A15 - test time norm. (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    eval:
      variant: no-daytime-norm
      overrides: ["eval.normalization={mode:dataset}"]
    paper: [0.1367, 6.449, 84.56, 0.1881, 8.524, 70.65, 0.1412, 7.234, 80.99]
