# repair=none: no hand repair. No options (the NoRepairConfig schema, base_none).
defaults:
  - base_none
  - _self_
