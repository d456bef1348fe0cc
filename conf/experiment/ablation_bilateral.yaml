# @package _global_
# Table II, "Bilateral relation": independent-arm fitting (baseline) vs the bilateral wrist
# relations (stage 2 of the IK). Evaluated on the bilateral signing sequences.
hydra:
  sweeper:
    params:
      targets.bilateral: false,true
