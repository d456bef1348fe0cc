# sink=rerun: recording.rrd (with output.rerun=true). Fields come from the RerunSinkConfig
# schema (base_rerun): enabled, images, jpeg_quality.
defaults:
  - base_rerun
  - _self_
