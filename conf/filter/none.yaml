# filter=none: no temporal conditioning. No options (the NoFilterConfig schema, base_none).
defaults:
  - base_none
  - _self_
