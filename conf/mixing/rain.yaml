# dT(r): day-clear plus day->rain translations, x = 50 %.
defaults:
  - none
  - _self_
conditions: [rain]
