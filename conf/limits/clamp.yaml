# limits=clamp: least-squares clamp onto the joint velocity limits at the original timing.
# Fields come from the ClampLimitsConfig schema (base_clamp): scale, max_arm_speed_deg_s.
defaults:
  - base_clamp
  - _self_
