# human=rig: the project's differentiable MHR-named upper-body and hand rig (no assets).
# Fields come from the RigConfig schema (base_rig): dtype, fit_iterations, fit_chunk_frames.
defaults:
  - base_rig
  - _self_
