# Haier S01 preset on top of its description file (plugins/robots/haier_s01/haier_s01.yaml).
# Override on the command line, e.g. robot.reference.left_elbow_joint=0.3 or
# robot.presets.grasp=[1.2,0.5,0.9,0.9,0.9,0.9].
defaults:
  - base_haier_s01
  - _self_
