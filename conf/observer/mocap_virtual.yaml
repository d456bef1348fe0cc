# A mocap file filmed by the virtual camera through the demo's realistic perception model:
# a ground-truth benchmark of the whole monocular pipeline (default reconstruction and
# repair). Fields as in observer=mocap (schema MocapObserverConfig, base_mocap).
defaults:
  - base_mocap
  - _self_
camera: virtual
perception: realistic
