# metric=truth_reconstruction: truth.*: the reconstruction against the truth. No options
# (the TruthReconstructionFamilyConfig schema, base_truth_reconstruction).
defaults:
  - base_truth_reconstruction
  - _self_
