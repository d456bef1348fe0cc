# @package _global_
# Section IV-C, model-space hand repair: without (baseline) vs with round-trip repair.
hydra:
  sweeper:
    params:
      repair: none,roundtrip
