# validator=mujoco_playback: kinematic MuJoCo playback: finite states, joint-limit
# violations, cross-arm clearance. Fields come from the MujocoPlaybackConfig schema
# (base_mujoco_playback): margin_m, strict.
defaults:
  - base_mujoco_playback
  - _self_
