# limits=retime: slow the timeline where the motion is faster than the joint limits. Fields
# come from the RetimeLimitsConfig schema (base_retime): scale, max_slowdown,
# max_arm_speed_deg_s.
defaults:
  - base_retime
  - _self_
