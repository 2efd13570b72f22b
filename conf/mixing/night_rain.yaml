# dT(nr): day-clear plus night and rain translations, x = 66 % (one third each).
defaults:
  - none
  - _self_
conditions: [night, rain]
