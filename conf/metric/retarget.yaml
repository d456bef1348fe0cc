# metric=retarget: retarget.*: arm geometry against the targets. No options (the
# RetargetFamilyConfig schema, base_retarget).
defaults:
  - base_retarget
  - _self_
