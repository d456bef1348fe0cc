"""``unified``: the paper's joint body--hand optimisation of one human-model state (eq. 4).

One differentiable human model (``human=rig`` or ``human=mhr``) is fitted to every
observation of a sequence at once. The optimised variables are exactly the paper's: the
20 bilateral clavicle-to-wrist parameters (``arms`` (T, 2, 10)), the two 54-dim hand
blocks (``hands`` (T, 2, 54)) and per-frame camera-translation increments
(``cam_increments`` (T, 3) [m], added to every landmark in camera coordinates); every
other model input (root orientation and translation, shape) stays at the model's
frame-wise initialisation (:meth:`HumanModel.initialise`), the root smoothed in time
(:func:`~.evidence.smooth_root`): every segment direction in the camera frame turns with it.

Objective (per frame, averaged over the sequence so weights do not depend on its length)::

    L = λ_b Σ c^b ρ(|Π(J^b) − û^b|² / σ_b²)            body 2D reprojection
      + λ_b3 Σ c^B ρ(|(J^b − J^n) − (X^b − X^n)|² / σ_B²)   frame-wise 3D body (not in
                                                        the paper: arms relative to the neck)
      + λ_2D Σ c^h ρ(|Π(J^h) − û^h|² / σ_h²)           21-point hand 2D reprojection
      + λ_3D Σ c^l ρ(|J̄^h − X̄^h|² / σ_3D²)            palm-normalised local hand (eq. 3)
      + λ_p (|Δarms|²/σ_arm² + |Δhands|²/σ_hand² + |Δcam|²/σ_cam²)     priors
      + λ_t (|D²arm joints|²/σ_a² + |D²hand|²/σ_ah² + |D²cam|²/σ_ac²    temporal
             + |D²arms|²/σ_aθ²)

with ρ a robust loss on the normalised squared residual
(:mod:`~retarget_plugins.reconstruction.robust`; Cauchy ``log(1 + s)`` by default) and D²
the second difference ``P_{t+1} − 2 P_t + P_{t−1}``, of the arm landmarks and of the arm
parameters themselves (the forearm twist and wrist angles move no arm landmark: without
their own term the palm orientation follows per-frame noise). Every σ is the residual's
expected size, so ``s = 1`` is "one typical error" and the λ are relative trust. Two stages,
as in the paper: (1) arms and camera only, on body 2D and the hand tracker's wrist, so the
wrist evidence positions the whole shoulder--elbow--wrist chain; (2) the hand blocks
released, with the complete 21-point 2D and local 3D hand terms.

The paper's eq. 4 has no 3D body term: its depth evidence is the body 2D, the bone lengths
and the priors and temporal terms around the frame-wise initialisation. With the frame-wise
3D body's arm landmarks as evidence (relative to its neck, so its absolute depth drift
does not count; ``weights.body_3d=0`` is the paper's objective), the realistic demo's true
arm directions are 40 % closer (README, "Reproducing the paper"); observers whose 3D body
is lifted from 2D mark it as no evidence (``Observations.init_body_3d_conf`` = 0).

Each stage is L-BFGS with a fixed iteration budget over all frames of a sequence at once:
one evaluation is one batched forward/backward of the model, and the temporal terms couple
only neighbouring frames. The landmark terms are one compiled kernel with their closed-form
gradient (:mod:`~retarget_plugins.reconstruction.unified_terms`), and the rig's forward is
compiled the same way (:mod:`~retarget_plugins.human.rig.kinematics`): as torch operations
both were per-operation overhead, a fixed cost per evaluation whatever the sequence's
length. A sequence longer than :attr:`UnifiedConfig.window_frames` is solved in overlapping
temporal windows blended at the seams (:func:`~.windows.windows`,
:func:`~.windows.blend_weights`): one L-BFGS over every frame shares one step length among
them all, so in the fixed budget it converges less the longer the sequence, and its memory
grows with the whole sequence; windows cost the same per frame at any length and converge
like a short sequence. Torch runs single-threaded (:attr:`UnifiedConfig.threads`): the
model's many small batched ops are faster on one thread than on two here.
``benchmarks/reconstruction.py`` ("Measured") holds the figures.

``HumanMotion.params`` of the result carries the model inputs (``arms``, ``hands``,
``cam_increments`` and the fixed ones, e.g. ``root_rotation``, ``root_translation``),
the per-frame hand-tracker confidence ``hand_confidence`` (T, 2), and, for a model whose
per-sequence shape lives in the model (the rig), that shape as ``shape.<field>`` arrays,
so that a repairer can regenerate the landmarks through the same model
(:func:`~.results.regenerate`).
"""
