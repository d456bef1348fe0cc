# @package _global_
# Table II, "Palm calibration": the human palm frame as the target (baseline) vs the
# relative palm calibration of eq. (11).
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    palm_calibration:
      name: Palm calibration
      key: targets.palm_calibration
      baseline: "false"
      variant: "true"
      table: II
      headline:
        - retarget.palm_deg_mean
hydra:
  sweeper:
    params:
      targets.palm_calibration: false,true
