# @package _global_
# A4 — + weak velocity supervision = md4all's baseline (the DD teacher of A11–A15).
defaults:
  - override /method: baseline
