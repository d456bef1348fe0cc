# observer=paper's sam_body4d source: the sam_body4d preset with the shared options of observer=paper.
defaults:
  - /observer@_here_: sam_body4d
  - _self_

fps: ${...fps}
image_size: ${oc.select:...image_size,null}
focal_px: ${...focal_px}
allow_pickle: ${...allow_pickle}
