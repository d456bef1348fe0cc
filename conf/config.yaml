# Primary config of `retarget`. The robot and the solver are not chosen here: add them on
# the command line with `+robot=<name> +solver=<name>` (`retarget-plugins` lists them).
defaults:
  - run_schema
  - human: rig
  - reconstruction: unified
  - repair: roundtrip
  # The observer after the reconstruction and the repair: an observer preset may choose
  # them (observer=mocap: the mocap is the reconstruction), and a preset's override
  # applies only to an entry listed before it. The command line still wins.
  - observer: demo
  - targets: relative_geometry
  - hands: handshape
  - clearance: bilateral
  - filter: gaussian
  - resample: none
  - limits: clamp
  - validator: mujoco_playback
  # The metric families, in the order metrics.json lists them (`~metrics.<name>` drops one).
  - metric@metrics.retarget: retarget
  - metric@metrics.truth_retarget: truth_retarget
  - metric@metrics.task: task
  - metric@metrics.temporal: temporal
  - metric@metrics.hands: hands
  - metric@metrics.reconstruction: reconstruction
  - metric@metrics.truth_reconstruction: truth_reconstruction
  - metric@metrics.roundtrip: roundtrip
  # The trajectory first (a later sink that fails cannot lose it); the plots, recording
  # and video before the report, which embeds and links them; metrics.json and report.md
  # last, so their timing.sinks_s covers every other sink and both show the same value.
  - sink@sinks.trajectory: trajectory
  - sink@sinks.plots: plots
  - sink@sinks.rerun: rerun
  - sink@sinks.video: video
  - sink@sinks.frame_errors: frame_errors
  - sink@sinks.metrics: metrics
  - sink@sinks.report: report
  - _self_

seed: 0
# The IK commands become the written trajectory through these command stages, in order; a
# nested list repeats until a round in which the clearance changes no frame (at most 8
# rounds, ending on its first step: the velocity limits). A stage set to none is skipped.
conditioning: [clearance, filter, [limits, clearance], resample, [limits, clearance]]
progress: true
output:
  dir: null
  video: false
  rerun: false

hydra:
  job:
    chdir: false
  # Hydra names its directories to the second, so two runs started in the same second
  # shared one. To the microsecond and with the process id (a resolver of the framework),
  # two processes never get one name; a sweep's jobs resolve its directory in their own
  # processes, so it carries the microseconds only (and each job claims its directory).
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}-${retarget.pid:}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}
  # Hydra's .hydra record is written by the run into the directory it claims
  # (retarget_framework.cli.hydra_record), never by Hydra before the claim.
  output_subdir: null
