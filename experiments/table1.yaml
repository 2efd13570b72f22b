# Paper Table 1 (tables/main_nuscenes.tex): self- and GT-supervised methods on the nuScenes
# validation set, GT up to 80 m. M* rows are median-scaled (pp_med), Mv / GT rows metric (pp).
id: table1
title: Self- and GT-supervised methods on the nuScenes validation set (80 m)
latex_label: table:main_nuscenes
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
  - name: "Monodepth2 (M*, a: dnr)"
    run: nuscenes/A0
    train: [ablation=A0]
    mode: pp_med
    paper: [0.1477, 6.771, 85.25, 2.3332, 32.940, 10.54, 0.4114, 9.442, 60.58]
  - name: "Monodepth2 (M*, d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1374, 6.692, 85.00, 0.2828, 9.729, 51.83, 0.1727, 7.743, 77.57]
  - name: "PackNet-SfM (Mv, d)"
    paper_only: other work (Guizilini et al., CVPR 2020)
    paper: [0.1567, 7.230, 82.64, 0.2617, 11.063, 56.64, 0.1645, 8.288, 77.07]
  - name: "R4Dyn w/o r in (Mvr, d)"
    paper_only: other work (Gasperini et al., RA-L 2021)
    paper: [0.1296, 6.536, 85.76, 0.2731, 12.430, 52.85, 0.1465, 7.533, 80.59]
  - name: "R4Dyn, radar (Mvr, d)"
    paper_only: other work (Gasperini et al., RA-L 2021)
    paper: [0.1259, 6.434, 86.97, 0.2194, 10.542, 62.28, 0.1337, 7.131, 83.91]
  - name: "RNW (M*, dn)"
    paper_only: other work (Wang et al., ICCV 2021)
    paper: [0.2872, 9.185, 56.21, 0.3333, 10.098, 43.72, 0.2952, 9.341, 57.21]
  - name: "baseline (Mv, d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1333, 6.459, 85.88, 0.2419, 10.922, 58.17, 0.1572, 7.453, 79.49]
  - name: "md4all-AD (Mv, dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1523, 6.853, 83.11, 0.2187, 9.003, 68.84, 0.1601, 7.832, 78.97]
  - name: "md4all-DD (Mv, dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1366, 6.452, 84.61, 0.1921, 8.507, 71.07, 0.1414, 7.228, 80.98]
  - name: "AdaBins (GT, a: dnr)"
    run: nuscenes/sup_all
    train: [ablation=sup_all]
    paper: [0.1384, 5.582, 81.31, 0.2296, 7.344, 63.95, 0.1726, 6.267, 76.01]
  - name: "md4all-AD (GT, dnT(r))"
    run: nuscenes/sup_ad_dnTr
    train: [ablation=sup_ad_dnTr]
    paper: [0.1206, 4.806, 88.03, 0.1821, 6.372, 75.33, 0.1562, 5.903, 82.82]
