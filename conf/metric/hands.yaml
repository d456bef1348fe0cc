# metric=hands: hands.*: hand states, switching, clearance edits. No options (the
# HandsFamilyConfig schema, base_hands).
defaults:
  - base_hands
  - _self_
