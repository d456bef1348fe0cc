# @package _global_
# Target frame: the paper's camera axes (baseline) vs the person's torso frame. Score it
# with the truth.* metrics (the robot against the true human geometry in the true torso
# frame, truth.camera.* in camera axes): each run's retarget.* self-report is measured in
# its own frame and cannot compare the two. Run it on sequences that turn and lean, e.g.
#   retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_frame observer.sequence=hard
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    torso_frame:
      name: Torso frame
      key: targets.frame
      baseline: camera
      variant: torso
      table: II
      headline:
        - truth.upper_arm_deg_mean
        - truth.forearm_deg_mean
        - truth.palm_deg_mean
        - truth.camera.upper_arm_deg_mean
        - truth.camera.forearm_deg_mean
        - truth.camera.palm_deg_mean
hydra:
  sweeper:
    params:
      targets.frame: camera,torso
