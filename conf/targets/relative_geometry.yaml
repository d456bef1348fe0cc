# targets=relative_geometry: arm directions, elbow, calibrated palm and bilateral relations
# (the paper). Fields come from the RelativeGeometryConfig schema (base_relative_geometry):
# frame, torso_smoothing_frames, calibration_frame, palm_calibration, bilateral,
# height_bound, bend_full_weight_deg, bend_zero_weight_deg, active_threshold_deg,
# palm_bridge_frames.
defaults:
  - base_relative_geometry
  - _self_
