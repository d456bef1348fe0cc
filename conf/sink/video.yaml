# sink=video: side_by_side.mp4 (with output.video=true). Fields come from the
# VideoSinkConfig schema (base_video): enabled, height, codec.
defaults:
  - base_video
  - _self_
