# The paper's observation sources merged by frame index (priority in this order):
# SAM 3D Body (frame-wise MHR initialisation), SAM-Body4D (video-level MHR70 keypoints and
# frame validity), Dyn-HaMR (2D hand landmarks, wrist-local 3D hands).
#   retarget ... observer=paper observer.sources.sam3d_body.path=A \
#     observer.sources.sam_body4d.path=B observer.sources.dyn_hamr.path=C \
#     observer.image_size=[1920,1080] observer.allow_pickle=true
# fps, image_size, focal_px and allow_pickle below are passed to every source (override one
# with observer.sources.<name>.<field>=...). Drop a source with
# ~observer/paper_source@observer.sources.<name>. align: strict | truncate (keep the
# common first frames when the sources' frame counts differ; noted in the report).
defaults:
  - base_paper
  - /observer/paper_source@sources.sam3d_body: sam3d_body
  - /observer/paper_source@sources.sam_body4d: sam_body4d
  - /observer/paper_source@sources.dyn_hamr: dyn_hamr
  - _self_

fps: 30.0  # [frames/s]
image_size: null  # [width, height] px
focal_px: null  # [px]
allow_pickle: false
