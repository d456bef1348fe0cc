# solver=pinocchio: four-stage damped least squares on Pinocchio's analytic Jacobians.
# Fields come from the PinocchioSolverConfig schema (base_pinocchio):
# weights.{upper_arm,forearm,bend,flexion,palm,position,bilateral_x,bilateral_y,regularization},
# candidates, library_size, max_iterations, tolerance, screen_tolerance, bilateral,
# branches, branch_tolerance, distal_starts, seed, workers, continuity, continuity_weight,
# continuity_candidates, continuity_tolerance, wrist_fade_frames.
defaults:
  - base_pinocchio
  - _self_
