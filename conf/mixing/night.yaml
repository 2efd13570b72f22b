# dT(n): day-clear plus day->night translations, x = 50 %.
defaults:
  - none
  - _self_
conditions: [night]
