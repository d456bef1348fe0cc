# reconstruction=late_fusion: frame-wise body with the hand tracker's local hands grafted at
# the wrists (baseline). No options (the LateFusionConfig schema, base_late_fusion).
defaults:
  - base_late_fusion
  - _self_
