# Paper appendix (tables/ext_main_nuscenes.tex): table1's models on all conditions combined and
# on night-rain, plus sqRel per condition (nuScenes validation set, 80 m).
id: nuscenes-extended
title: All conditions and night-rain on the nuScenes validation set (80 m)
latex_label: table:ext_main_nuscenes
dataset: nuscenes
split: val
cap: 80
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
  - {group: day-clear, metric: sq_rel}
  - {group: night, metric: sq_rel}
  - {group: day-rain, metric: sq_rel}
rows:
  - name: "md2 (d)"
    run: nuscenes/A3
    train: [ablation=A3]
    mode: pp_med
    paper: [0.1576, 2.002, 7.164, 80.49, 0.3148, 3.001, 9.523, 46.72, 1.820, 2.879, 2.296]
  - name: "R4Dyn, radar (d)"
    paper_only: other work (Gasperini et al., RA-L 2021)
    paper: [0.1365, 1.830, 6.957, 84.01, 0.2431, 2.945, 10.055, 56.95, 1.661, 2.889, 1.938]
  - name: "RNW (dn)"
    paper_only: other work (Wang et al., ICCV 2021)
    paper: [0.2931, 3.557, 9.304, 55.13, 0.3400, 4.783, 10.189, 44.68, 3.433, 4.066, 3.796]
  - name: "baseline (d)"
    run: nuscenes/A4
    train: [ablation=A4]
    paper: [0.1480, 2.032, 7.065, 82.08, 0.2684, 3.368, 10.664, 53.54, 1.738, 2.776, 2.273]
  - name: "md4all-AD (dT(nr))"
    run: nuscenes/A10
    train: [ablation=A10]
    paper: [0.1602, 2.245, 7.226, 81.02, 0.2470, 3.442, 9.153, 65.17, 2.141, 2.991, 2.259]
  - name: "md4all-DD (dT(nr))"
    run: nuscenes/A14
    train: [ablation=A14]
    teacher: nuscenes/A4
    paper: [0.1429, 1.828, 6.782, 82.67, 0.2143, 2.628, 8.376, 68.03, 1.752, 2.386, 1.829]
  - name: "AdaBins (a)"
    run: nuscenes/sup_all
    train: [ablation=sup_all]
    paper: [0.1604, 1.103, 5.868, 78.72, 0.2343, 1.704, 7.088, 61.62, 0.980, 1.773, 1.249]
  - name: "md4all-AD, GT (dnT(r))"
    run: nuscenes/sup_ad_dnTr
    train: [ablation=sup_ad_dnTr]
    paper: [0.1328, 0.952, 5.139, 85.92, 0.1967, 1.632, 6.423, 71.67, 0.821, 1.525, 1.199]
