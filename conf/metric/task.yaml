# metric=task: task.*: reach-to-grasp outcomes in the robot's workspace. No options (the
# TaskFamilyConfig schema, base_task).
defaults:
  - base_task
  - _self_
