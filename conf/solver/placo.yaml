# solver=placo: four-stage Placo task-space QP (axis-align, orientation, relative position,
# joints, regularisation). Fields come from the PlacoSolverConfig schema (base_placo):
# weights.{upper_arm,forearm,bend,flexion,palm,position,bilateral_x,bilateral_y,regularization},
# candidates, library_size, max_iterations, tolerance, screen_tolerance, bilateral,
# branches, branch_tolerance, distal_starts, seed, workers, continuity, continuity_weight,
# continuity_candidates, continuity_tolerance, wrist_fade_frames, damping, dt,
# velocity_limits.
defaults:
  - base_placo
  - _self_
