# limits=none: no velocity conditioning. No options (the NoLimitsConfig schema, base_none).
defaults:
  - base_none
  - _self_
