# hands=handshape: finger features -> handshape states (Viterbi) -> calibrated robot
# presets. Fields come from the HandshapeConfig schema (base_handshape): mode,
# switch_penalty, min_dwell_frames, prototypes, approach_fraction, min_reach,
# grasp_min_frames, max_path_ratio, slow_fraction, unseen_state, bridge_frames,
# grasp_window_s.
defaults:
  - base_handshape
  - _self_
