# robot=urdf: any robot from its YAML description and URDF (robot.description=<file>).
# Fields come from the UrdfRobotConfig schema (base_urdf): description, name, summary, urdf,
# package_dirs, arms, hands, presets, substitutes, reference_state, reference, locked,
# velocity_limits, acceleration_limits, mujoco_compatible, notes.
defaults:
  - base_urdf
  - _self_
