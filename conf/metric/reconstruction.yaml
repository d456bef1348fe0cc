# metric=reconstruction: reconstruction.*: the motion against the observations. No options
# (the ReconstructionFamilyConfig schema, base_reconstruction).
defaults:
  - base_reconstruction
  - _self_
