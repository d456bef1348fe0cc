# metric=truth_retarget: truth.*: the robot against the truth. No options (the
# TruthRetargetFamilyConfig schema, base_truth_retarget).
defaults:
  - base_truth_retarget
  - _self_
