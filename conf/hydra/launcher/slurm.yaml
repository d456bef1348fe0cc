# Submitit launcher for a Slurm cluster: one Slurm job per sweep point.
# Needs the `slurm` extra: pip install -e ".[slurm]". Select with hydra/launcher=slurm;
# adjust the partition and limits to your cluster.
defaults:
  - submitit_slurm
  - _self_

partition: null
timeout_min: 60
cpus_per_task: 2
mem_gb: 8
tasks_per_node: 1
nodes: 1
array_parallelism: 16
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
