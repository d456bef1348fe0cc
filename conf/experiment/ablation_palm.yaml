# @package _global_
# Table II, "Palm calibration": the human palm frame as the target (baseline) vs the
# relative palm calibration of eq. (11).
hydra:
  sweeper:
    params:
      targets.palm_calibration: false,true
