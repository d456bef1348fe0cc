# pose-format .pose files: MediaPipe Holistic (with world landmarks), its reduced layout,
# OpenPose (BODY_25 + face + hands, 137 points) or COCO-WholeBody from MMPose (133 points);
# layouts without world landmarks are lifted from 2D (plugins/observers/lift2d/). One
# file, or a directory whose *.pose files are each a sequence. Fields come from the
# PoseFileObserverConfig schema (base_pose_file):
#   path (required), focal_px [px] (default sqrt(W²+H²) of the header's size), person (index, default 0)
# e.g. retarget +robot=haier_s01 +solver=placo observer=pose_file observer.path=clips/
defaults:
  - base_pose_file
  - _self_
