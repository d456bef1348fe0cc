# human=mhr: Meta's MHR body model from its TorchScript asset
# (human.model_path=mhr_model.pt). Fields come from the MHRConfig schema (base_mhr):
# model_path, dtype, neck_joint, shoulder_joints, elbow_joints, wrist_joints, hand_joints.
defaults:
  - base_mhr
  - _self_
