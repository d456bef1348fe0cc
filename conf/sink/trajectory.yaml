# sink=trajectory: trajectory.npz and .csv. No options (the TrajectorySinkConfig schema,
# base_trajectory).
defaults:
  - base_trajectory
  - _self_
