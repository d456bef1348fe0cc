# hands=none: hold the reference handshape. No options (the HoldReferenceConfig schema,
# base_none).
defaults:
  - base_none
  - _self_
