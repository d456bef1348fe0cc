# clearance=bilateral: keep left- and right-arm collision geometry a margin apart (Pinocchio
# + coal). Fields come from the BilateralClearanceConfig schema (base_bilateral): margin_m,
# max_iterations, ramp_s.
defaults:
  - base_bilateral
  - _self_
