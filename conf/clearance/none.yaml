# clearance=none: no cross-arm clearance check. No options (the NoClearanceConfig schema,
# base_none).
defaults:
  - base_none
  - _self_
