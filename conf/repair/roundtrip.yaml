# Model-space repair of round-trip hand outliers (section IV-A). Fields come from the
# RoundTripConfig schema (base_roundtrip): detector.{jump,agree,reversal_cos,
# low_confidence,low_confidence_factor,max_span}, distal_arm_dofs. The landmarks are
# regenerated through the run's `human=` model (the reconstruction's).
defaults:
  - base_roundtrip
  - _self_
human: ${human}
