"""Why the rig's forward and backward are compiled kernels (a measurement, not a test).

Times one forward + backward of the rig (inputs to camera-frame landmarks, then the
gradient of a random cotangent with respect to ``arms`` and ``hands``) two ways, at 1
frame and at 73 (the ``asl_house`` video's length):

- ``torch``: the rig's torch chain (:mod:`retarget_plugins.human.rig.chain`, the soft
  limits and :func:`~retarget_plugins.human.hand_block.decode`) with autograd, on one
  thread as the reconstruction runs torch: what the model evaluated before the kernels;
- ``compiled``: :meth:`RigHumanModel.forward_vjp`, the kernels of
  :mod:`~retarget_plugins.human.rig.joint_angles` and
  :mod:`~retarget_plugins.human.rig.kinematics` with their closed-form backward.

It also counts how often one unified reconstruction evaluates the rig's landmark kernel
(``--sequence``, a demo sequence with realistic perception), in all and in the
initialisation's fit (its polish): the per-call cost is paid that many times::

    python benchmarks/rig_kinematics.py --out benchmarks/results/rig_kinematics.json

Recorded when the kernels replaced torch (commit 47b173b, this project's 2-core machine):
torch 7.5 ms at 1 frame and 9.9 ms at 73 (per-operation dispatch and graph bookkeeping,
not arithmetic); a vectorised numpy version, not kept, was still 3.3 ms at 73 frames; the
unified reconstruction evaluated the rig about 130 times per sequence (L-BFGS) and the
fit's polish about 40 more.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import torch
from machine import machine_info

from retarget_plugins.human import hand_block
from retarget_plugins.human.rig.chain import ARM_LIMITS, R_FACING_CAMERA
from retarget_plugins.human.rig.fit import Fitter
from retarget_plugins.human.rig.kinematics import RigKinematics
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.human.rig.shape import SIDE_MIRROR
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.unified.reconstructor import Unified

FRAMES = (1, 73)
SEED = 0


def inputs(frames: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """In-limit arms and hand DoFs of a person facing the camera 2.5 m away."""
    lo, hi = ARM_LIMITS[:, 0], ARM_LIMITS[:, 1]
    dlo, dhi = hand_block.HAND_DOF_LIMITS[:, 0], hand_block.HAND_DOF_LIMITS[:, 1]
    dofs = torch.as_tensor(dlo + (dhi - dlo) * rng.uniform(size=(frames, 2, 27)))
    return {
        "arms": lo + (hi - lo) * rng.uniform(size=(frames, 2, 10)),
        "hands": hand_block.encode(dofs).numpy(),
        "root_rotation": np.broadcast_to(R_FACING_CAMERA, (frames, 3, 3)).copy(),
        "root_translation": np.broadcast_to([0.0, -0.3, 2.5], (frames, 3)).copy(),
    }


def torch_step(model: RigHumanModel, p: dict[str, np.ndarray], g: tuple[np.ndarray, ...]) -> None:
    """Forward through the torch chain, then autograd's backward of ``g`` (body, hands)."""
    arms = torch.as_tensor(p["arms"]).requires_grad_(True)
    blocks = torch.as_tensor(p["hands"]).requires_grad_(True)
    R, t = torch.as_tensor(p["root_rotation"]), torch.as_tensor(p["root_translation"])
    side = torch.as_tensor(SIDE_MIRROR)[:, None]
    arm = model.arm_chain(model.limited_arms(arms))
    local = model.hand_points(hand_block.decode(blocks))
    hands = arm.wrist[..., None, :] + local @ arm.hand.transpose(-1, -2)
    joints = torch.stack([arm.shoulder, arm.elbow, arm.wrist], dim=2) * side
    Rt = R.transpose(-1, -2)[:, None]
    joints_cam = joints @ Rt + t[:, None, None]
    hands_cam = (hands * side) @ Rt + t[:, None, None]
    body = torch.cat([t[:, None], joints_cam.transpose(1, 2).reshape(-1, 6, 3)], dim=1)
    g_body, g_hands = (torch.as_tensor(x) for x in g)
    ((body * g_body).sum() + (hands_cam * g_hands).sum()).backward()


def compiled_step(
    model: RigHumanModel, p: dict[str, np.ndarray], g: tuple[np.ndarray, ...]
) -> None:
    """:meth:`RigHumanModel.forward_vjp` and its vector-Jacobian product of ``g``."""
    _, _, vjp = model.forward_vjp(p, ("arms", "hands"))
    vjp(*g)


def median_ms(step: Any, model: RigHumanModel, frames: int, warmup: int, repeats: int) -> float:
    rng = np.random.default_rng(SEED)
    p = inputs(frames, rng)
    g = (rng.normal(size=(frames, 7, 3)), rng.normal(size=(frames, 2, 21, 3)))
    seconds = []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        step(model, p, g)
        if i >= warmup:
            seconds.append(time.perf_counter() - start)
    return 1e3 * float(np.median(seconds))


def evaluations(sequence: str) -> dict[str, int]:
    """Calls of the landmark kernel in one unified reconstruction of ``sequence``."""
    obs = DemoObserver(sequence=sequence, perception="realistic").observe(sequence)
    fit_calls = 0
    fit = Fitter.fit
    with mock.patch.object(
        RigKinematics, "landmarks", autospec=True, side_effect=RigKinematics.landmarks
    ) as landmarks:

        def counted_fit(self: Fitter, *args: Any) -> Any:
            nonlocal fit_calls
            before = landmarks.call_count
            result = fit(self, *args)
            fit_calls += landmarks.call_count - before
            return result

        with mock.patch.object(Fitter, "fit", counted_fit):
            Unified(RigHumanModel()).reconstruct(obs)
    return {"frames": obs.frames, "total": landmarks.call_count, "fit": fit_calls}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--sequence", default="person", help="demo sequence to count on")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the reconstruction runs torch (reconstruction.threads=1)
    model = RigHumanModel()
    rows = [
        {
            "frames": frames,
            "torch_ms": median_ms(torch_step, model, frames, args.warmup, args.repeats),
            "compiled_ms": median_ms(compiled_step, model, frames, args.warmup, args.repeats),
        }
        for frames in FRAMES
    ]
    counts = evaluations(args.sequence)
    print("rig forward + backward, median ms per call")
    print("| frames | torch autograd | compiled |")
    print("|---:|---:|---:|")
    for r in rows:
        print(f"| {r['frames']} | {r['torch_ms']:.2f} | {r['compiled_ms']:.3f} |")
    print(
        f"unified reconstruction of {args.sequence!r} ({counts['frames']} frames): "
        f"{counts['total']} landmark evaluations, {counts['fit']} of them in the fit"
    )
    if args.out is not None:
        result = {"machine": machine_info(), "forward_backward": rows, "evaluations": counts}
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
