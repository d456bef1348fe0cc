# Ray launcher on a local Ray instance (or an existing cluster: set ray.init.address).
# Needs the `ray` extra: pip install -e ".[ray]". Select with hydra/launcher=ray_local.
defaults:
  - ray
  - _self_

ray:
  init:
    # null starts a local instance; "auto" joins a running cluster (`ray start --head`).
    address: null
    num_cpus: 2
  remote:
    num_cpus: 1
