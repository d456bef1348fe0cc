"""``human=rig``: the project's differentiable upper-body + hand rig, parameterised like MHR.

- :mod:`.shape`: the per-sequence dimensions (:class:`~.shape.RigShape`) and the torso
  frames they are measured in (numpy only);
- :mod:`.chain`: the chain's parameters, limits, frames and conventions, and its forward
  kinematics in torch (the readable reference);
- :mod:`.kinematics`: the chain's landmarks as a compiled kernel with its closed-form
  backward; :mod:`.joint_angles`: the inputs' soft limits and hand decoding, compiled;
- :mod:`.fit`: the inputs fitted to frame-wise 3D landmarks (closed form, then L-BFGS);
- :mod:`.hand_only`: frame-wise landmarks for a hand close-up without a body;
- :mod:`.model`: :class:`~.model.RigHumanModel`, the human model built on them.

This file imports nothing: registering the plugins imports :mod:`.shape` (through the 2D
lift), which must not import torch.
"""
