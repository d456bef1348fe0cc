# solver=batched: the pinocchio solver's four-stage LM vectorised over all frames x
# candidates (batched analytic FK and Jacobians). Fields come from the BatchedSolverConfig
# schema (base_batched):
# weights.{upper_arm,forearm,bend,flexion,palm,position,bilateral_x,bilateral_y,regularization},
# candidates, library_size, max_iterations, tolerance, screen_tolerance, bilateral,
# branches, branch_tolerance, distal_starts, seed, workers, continuity, continuity_weight,
# continuity_candidates, continuity_tolerance, wrist_fade_frames.
defaults:
  - base_batched
  - _self_
