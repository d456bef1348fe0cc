# @package _global_
# Table II, "Bilateral relation": independent-arm fitting (baseline) vs the bilateral wrist
# relations (stage 2 of the IK). Evaluated on the bilateral signing sequences.
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    bilateral_relation:
      name: Bilateral relation
      key: targets.bilateral
      baseline: "false"
      variant: "true"
      table: II
      headline:
        - retarget.wrist_sep_err
        - retarget.height_order_agreement
hydra:
  sweeper:
    params:
      targets.bilateral: false,true
