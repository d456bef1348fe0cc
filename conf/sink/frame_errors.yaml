# sink=frame_errors: frame_errors.npz: per-frame retargeting errors behind the metrics. No
# options (the FrameErrorsSinkConfig schema, base_frame_errors).
defaults:
  - base_frame_errors
  - _self_
