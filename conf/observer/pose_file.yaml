# pose-format .pose files (MediaPipe Holistic, its reduced layout, or OpenPose): one file,
# or a directory whose *.pose files are each a sequence. Fields come from the
# PoseFileObserverConfig schema (base_pose_file):
#   path (required), focal_px [px] (default sqrt(W²+H²)), person (index, default 0)
# e.g. retarget +robot=haier_s01 +solver=placo observer=pose_file observer.path=clips/
defaults:
  - base_pose_file
  - _self_
