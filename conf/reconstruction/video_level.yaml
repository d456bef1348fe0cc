# Table I baseline: the human model fitted to video-level body 2D only, frame-wise hands.
# Fields come from the VideoLevelConfig schema (base_video_level).
defaults:
  - base_video_level
  - _self_
human: ${human}
