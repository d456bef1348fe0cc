# @package _global_
# Target frame: the paper's camera axes (baseline) vs the person's torso frame. Score it
# with the truth.* metrics (the robot against the true human geometry in the true torso
# frame, truth.camera.* in camera axes): each run's retarget.* self-report is measured in
# its own frame and cannot compare the two. Run it on sequences that turn and lean, e.g.
#   retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_frame observer.sequence=hard
hydra:
  sweeper:
    params:
      targets.frame: camera,torso
