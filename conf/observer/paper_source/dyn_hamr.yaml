# observer=paper's dyn_hamr source: the dyn_hamr preset with the shared options of observer=paper.
defaults:
  - /observer@_here_: dyn_hamr
  - _self_

fps: ${...fps}
image_size: ${oc.select:...image_size,null}
focal_px: ${...focal_px}
