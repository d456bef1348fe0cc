# MediaPipe Pose (body 2D, visibility, frame validity, 3D initialisation) and MediaPipe
# Hands (hand 2D and wrist-local 3D, assigned to the person's wrists by geometry) on a video
# file, on the CPU. Fields come from the VideoObserverConfig schema (base_video):
#   path (required), focal_px [px] (default sqrt(W²+H²)), max_frames, mirrored,
#   body_model_complexity 0|1|2, hand_model_complexity 0|1, body_min_confidence,
#   hand_min_detection_confidence, hand_min_tracking_confidence,
#   require_body (true: a video without a torso fails clearly), cache (true), cache_dir (default ~/.cache/retarget_framework/perception)
# e.g. retarget +robot=haier_s01 +solver=placo observer=video observer.path=clip.mp4
defaults:
  - base_video
  - _self_
