# Paper appendix (tables/dense.tex): preliminary results on DENSE (fog, snow). Paper numbers
# only: md4all has no DENSE reader, no fog/snow translations and no Boreas pre-training (spec §13).
id: dense
title: Preliminary results on DENSE (day-clear, fog, snow)
latex_label: table:dense
dataset: dense
split: test
cap: 80
mode: pp
columns:
  - {group: day-clear, metric: abs_rel}
  - {group: day-clear, metric: a1}
  - {group: fog, metric: abs_rel}
  - {group: fog, metric: a1}
  - {group: snow, metric: abs_rel}
  - {group: snow, metric: a1}
rows:
  - name: "md2 (d)"
    paper_only: DENSE is not supported (no reader, CAN-bus velocity or Boreas pre-training)
    paper: [0.1642, 82.35, 0.1698, 81.97, 0.1798, 76.68]
  - name: "md4all-DD (dT(fs), x = 66 %)"
    paper_only: DENSE is not supported (no reader, fog/snow translations or Boreas pre-training)
    paper: [0.1520, 83.54, 0.1524, 83.36, 0.1788, 77.93]
