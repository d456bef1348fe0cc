# reconstruction=framewise: frame-wise 3D initialisation taken as is (baseline), gaps
# bridged. No options (the FramewiseConfig schema, base_framewise).
defaults:
  - base_framewise
  - _self_
