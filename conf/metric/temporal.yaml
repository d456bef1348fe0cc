# metric=temporal: temporal.*: joint-step statistics (Table III). No options (the
# TemporalFamilyConfig schema, base_temporal).
defaults:
  - base_temporal
  - _self_
