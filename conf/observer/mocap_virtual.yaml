# A mocap file filmed by the virtual camera through the demo's realistic perception model:
# a ground-truth benchmark of the whole monocular pipeline (default reconstruction and
# repair). Fields as in observer=mocap (schema MocapVirtualConfig, base_mocap_virtual:
# camera virtual, perception realistic).
defaults:
  - base_mocap_virtual
  - _self_
