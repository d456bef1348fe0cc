# metric=roundtrip: round-trip hand outliers before and after the repair. Fields come from
# the RoundTripFamilyConfig schema (base_roundtrip):
# detector.{jump,agree,reversal_cos,low_confidence,low_confidence_factor,max_span}.
defaults:
  - base_roundtrip
  - _self_
