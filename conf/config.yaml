# Primary config of `retarget`. The robot and the solver are not chosen here: add them on
# the command line with `+robot=<name> +solver=<name>` (`retarget-plugins` lists them).
defaults:
  - run_schema
  - observer: demo
  - human: rig
  - reconstruction: unified
  - repair: roundtrip
  - targets: relative_geometry
  - hands: handshape
  - clearance: bilateral
  - filter: gaussian
  - resample: none
  - validator: mujoco_playback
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
progress: true
output:
  dir: null
  video: false
  rerun: false

hydra:
  job:
    chdir: false
