# targets=absolute_position: scaled elbow and wrist positions (baseline). Fields come from
# the AbsolutePositionConfig schema (base_absolute_position): frame, torso_smoothing_frames,
# calibration_frame, palm_calibration, active_threshold_deg, palm_bridge_frames.
defaults:
  - base_absolute_position
  - _self_
