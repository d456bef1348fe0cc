"""The rig's inputs fitted to camera-frame 3D landmarks, batched over frames: a closed form
(torso frame from shoulders, hips and neck; clavicle and arm angles from the shoulder ->
elbow -> wrist geometry; the wrist from the palm by Procrustes; finger angles joint by
joint), then an L-BFGS polish of the frames it leaves off (noise, limits) on the compiled
kinematics.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from retarget_framework import lbfgs
from retarget_framework.errors import InputError
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_THUMB,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    FloatArray,
)
from retarget_plugins.human import hand_block
from retarget_plugins.human.rig.chain import FINGER_LANDMARKS, ChainConstants, arm_chain
from retarget_plugins.human.rig.joint_angles import soft_limits
from retarget_plugins.human.rig.kinematics import FINGER_DOF0, THUMB_DOFS, RigKinematics
from retarget_plugins.human.rig.shape import nearest_true, torso_frames
from retarget_plugins.human.rotations import (
    axis_angle_to_matrix,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    procrustes_rotation,
    rot_x,
    rot_z,
    rotation_between,
)

_THUMB0, _THUMB1, _THUMB2, _THUMB3 = THUMB_DOFS  # DoF offsets of the thumb joints
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}

PLANE_EPS = 1e-9  # below this the flexion plane of a straight finger is undefined
POLISH_TOLERANCE = 2e-4  # [m] frames whose worst closed-form landmark error is below this
# (squared, summed over the frame) skip the polish
# Clavicle rolls about the neck->shoulder line tried by the closed-form fit [rad].
CLAVICLE_ROLL_RANGE = 0.5
CLAVICLE_ROLL_CANDIDATES = 11


def _finite_rows(x: FloatArray) -> np.ndarray:
    return np.all(np.isfinite(x), axis=-1)


class Fitter:
    """Closed-form + polish fit of the rig's inputs to 3D landmarks
    (:meth:`~.model.RigHumanModel.fit_to_landmarks`).

    ``constants`` are the chain's in the fit's dtype, ``kinematics`` the compiled kernel
    of the same shape; the polish takes at most ``iterations`` L-BFGS steps (0: none) per
    group of ``chunk_frames`` frames.
    """

    def __init__(
        self,
        constants: ChainConstants,
        kinematics: RigKinematics,
        *,
        iterations: int,
        chunk_frames: int,
    ) -> None:
        self.c = constants
        self.dtype = constants.arm_lo.dtype
        self.kinematics = kinematics
        self.iterations = iterations
        self.chunk_frames = chunk_frames

    def t(self, a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=self.dtype)

    def fit(
        self, body_3d: FloatArray, hands_3d: FloatArray | None, valid: np.ndarray
    ) -> dict[str, torch.Tensor]:
        body = np.asarray(body_3d, dtype=np.float64)
        T = body.shape[0]
        if body.shape != (T, len(BODY_KEYPOINTS), 3):
            raise InputError(
                f"body_3d has shape {body.shape}, expected (T, {len(BODY_KEYPOINTS)}, 3)"
            )
        if hands_3d is not None and np.shape(hands_3d) != (T, 2, N_HAND_LANDMARKS, 3):
            raise InputError(f"hands_3d has shape {np.shape(hands_3d)}, expected ({T}, 2, 21, 3)")
        R_np, origin_np = torso_frames(body)
        arm_pts = np.stack(
            [
                np.stack([body[:, _KP[f"{s}_{j}"]] for s in ("left", "right")], axis=1)
                for j in ("shoulder", "elbow", "wrist")
            ],
            axis=2,
        )  # (T, 2, 3 joints, 3)
        ok = (
            np.asarray(valid, dtype=bool)
            & _finite_rows(origin_np)
            & np.all(np.isfinite(R_np), axis=(1, 2))
            & np.all(np.isfinite(arm_pts), axis=(1, 2, 3))
        )
        if not ok.any():
            raise InputError(
                "fit_to_landmarks: no valid frame has finite shoulders, elbows and wrists"
            )
        # Frames without a usable body hold the nearest usable frame's root.
        nearest = nearest_true(ok)
        R_root = self.t(R_np[nearest])
        t_root = self.t(origin_np[nearest])
        arm_obs = self.t(np.where(ok[:, None, None, None], arm_pts, arm_pts[nearest]))
        if hands_3d is not None:
            hand_np = np.asarray(hands_3d, dtype=np.float64)
            hand_ok = ok[:, None] & np.all(np.isfinite(hand_np), axis=(2, 3))
            hand_obs = self.t(np.where(hand_ok[..., None, None], hand_np, 0.0))
        else:
            hand_ok = np.zeros((T, 2), dtype=bool)
            hand_obs = torch.zeros(T, 2, N_HAND_LANDMARKS, 3, dtype=self.dtype)
        hand_mask = self.t(hand_ok)
        # Observations into canonical torso coordinates (neck origin, left-side chain).
        side = self.c.side
        arm_can = ((arm_obs - t_root[:, None, None]) @ R_root[:, None]) * side[:, None, :]
        hand_can = ((hand_obs - t_root[:, None, None]) @ R_root[:, None]) * side[:, None, :]
        with torch.no_grad():
            arms = self._arm_angles(arm_can, hand_can, hand_mask)
            chain = arm_chain(
                self.c, hand_block.soft_limit(arms, self.c.arm_lo, self.c.arm_hi, self.c.arm_m)
            )
            local = (hand_can - hand_can[..., :1, :]) @ chain.hand / self.c.scale
            dofs = torch.where(hand_mask[..., None] > 0, self._finger_angles(local), 0.0)
        arms_raw, dof_raw = self._polish(
            arms, hand_block.unlimit_dofs(dofs), R_root, t_root, arm_obs, hand_obs,
            self.t(ok), hand_mask,
        )  # fmt: skip
        arms_out = hand_block.soft_limit_inverse(
            hand_block.soft_limit(arms_raw, self.c.arm_lo, self.c.arm_hi, self.c.arm_m),
            self.c.arm_lo,
            self.c.arm_hi,
            self.c.arm_m,
        )
        return {
            "arms": arms_out,
            "hands": hand_block.encode(hand_block.limit_dofs(dof_raw)),
            "root_rotation": R_root,
            "root_translation": t_root,
        }

    def _unlimit_arms(self, angles: torch.Tensor) -> torch.Tensor:
        return hand_block.soft_limit_inverse(angles, self.c.arm_lo, self.c.arm_hi, self.c.arm_m)

    def _arm_angles(
        self, arm: torch.Tensor, hand: torch.Tensor, hand_mask: torch.Tensor
    ) -> torch.Tensor:
        """Raw arm parameters (T, 2, 10) from canonical shoulder/elbow/wrist (T, 2, 3, 3).

        The closed form leaves two choices per arm: the clavicle's roll about the
        neck→shoulder line (the landmarks fix only the shoulder's direction; the roll tilts
        the upper arm's parent frame, trading clavicle rx against shoulder flexion) and the
        (twist, bend) vs (twist ± π, −bend) branch of a nearly straight elbow. Every
        combination of :data:`CLAVICLE_ROLL_CANDIDATES` rolls and both branches is solved
        at once, and each arm keeps the one whose limited pose best reproduces its
        shoulder, elbow, wrist and palm.
        """
        c = self.c
        rolls = torch.linspace(-CLAVICLE_ROLL_RANGE, CLAVICLE_ROLL_RANGE, CLAVICLE_ROLL_CANDIDATES)
        roll = torch.cat([rolls, rolls]).to(self.dtype)[:, None, None]  # (C, 1, 1)
        flip = torch.cat([torch.zeros_like(rolls), torch.ones_like(rolls)]).bool()[:, None, None]
        palm = self._palm_rotation(hand)
        cand = self._arm_branch(arm, palm, hand_mask, roll, flip)  # (C, T, 2, 10) raw
        chain = arm_chain(c, hand_block.soft_limit(cand, c.arm_lo, c.arm_hi, c.arm_m))
        err = sum(
            ((p - arm[..., k, :]) ** 2).sum(-1)
            for k, p in enumerate((chain.shoulder, chain.elbow, chain.wrist))
        )
        mcp_rest = c.finger_mcp * c.scale  # (2, 4, 3) hand frame
        palm_pts = mcp_rest @ chain.hand.transpose(-1, -2) + chain.wrist[..., None, :]
        ids = [f[0] for f in FINGER_LANDMARKS]
        palm_err = ((palm_pts - hand[..., ids, :]) ** 2).sum(-1).sum(-1)
        err = err + torch.where(hand_mask > 0, palm_err, 0.0)
        # Prefer the unrolled, positive-bend candidate on ties (straight arms, no hand).
        prior = 1e-9 * (roll.abs() + flip)
        best = (err + prior).argmin(dim=0)  # (T, 2)
        return torch.take_along_dim(cand, best[None, ..., None], dim=0)[0]

    def _arm_branch(
        self,
        arm: torch.Tensor,
        palm: torch.Tensor,
        hand_mask: torch.Tensor,
        roll: torch.Tensor,
        flip: torch.Tensor,
    ) -> torch.Tensor:
        """One closed-form branch (raw (C, T, 2, 10)) per clavicle roll and elbow branch."""
        c = self.c
        sh, el, wr = arm[..., 0, :], arm[..., 1, :], arm[..., 2, :]
        # Clavicle: the minimal rotation onto the observed shoulder, then a roll about it.
        s_dir = sh / torch.linalg.vector_norm(sh, dim=-1, keepdim=True).clamp_min(1e-12)
        R_min = rotation_between(c.clavicle.expand_as(sh), sh)
        R_roll = axis_angle_to_matrix(s_dir * roll[..., None])
        clav = self._clip(matrix_to_euler_xyz(R_roll @ R_min), 0, 3)
        R_clav = euler_xyz_to_matrix(clav)
        # Upper arm: swing (ry, rz) from its direction, twist from the elbow's bend plane.
        base = R_clav @ c.uparm_rest
        u = (base.transpose(-1, -2) @ (el - sh)[..., None])[..., 0]
        u = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True).clamp_min(1e-12)
        ry = torch.asin((-u[..., 2]).clamp(-1.0, 1.0))
        rz = torch.atan2(u[..., 1], u[..., 0])
        R_swing = base @ euler_xyz_to_matrix(torch.stack([torch.zeros_like(ry), ry, rz], -1))
        g = (R_swing.transpose(-1, -2) @ (wr - el)[..., None])[..., 0]
        twist = torch.atan2(g[..., 2], g[..., 1])
        bend = torch.atan2(torch.sqrt(g[..., 1] ** 2 + g[..., 2] ** 2), g[..., 0])
        twist = torch.where(flip, twist - torch.pi * torch.sign(twist), twist)
        bend = torch.where(flip, -bend, bend)
        up = self._clip(torch.stack([twist, ry, rz], -1), 3, 6)
        R_up = base @ euler_xyz_to_matrix(up)
        bend = self._clip(bend[..., None], 6, 7)[..., 0]
        R_fore = R_up @ rot_z(bend)
        # Forearm twist and wrist: R_fore^T R_hand = Rx(a) Rz(b) Ry(c), hand from the palm.
        A = R_fore.transpose(-1, -2) @ palm
        a = torch.atan2(A[..., 2, 1], A[..., 1, 1])
        b = torch.asin((-A[..., 0, 1]).clamp(-1.0, 1.0))
        cc = torch.atan2(A[..., 0, 2], A[..., 0, 0])
        wrist = torch.stack([a, cc, b], -1)  # (twist, ry, rz); neutral without a hand
        wrist = torch.where(hand_mask[..., None] > 0, wrist, 0.0)
        wrist = self._clip(wrist, 7, 10)
        clav, up, bend = (
            torch.broadcast_to(v, wrist.shape[:-1] + v.shape[-1:])
            for v in (clav, up, bend[..., None])
        )
        return self._unlimit_arms(torch.cat([clav, up, bend, wrist], dim=-1))

    def _clip(self, angles: torch.Tensor, start: int, stop: int) -> torch.Tensor:
        """Clamp a slice of desired arm angles to their limits (what the arm can reach), so
        later joints are solved from the reached pose; inside the limits the soft limit's
        inverse then reproduces them exactly."""
        s = slice(start, stop)
        return torch.minimum(torch.maximum(angles, self.c.arm_lo[s]), self.c.arm_hi[s])

    def _palm_rotation(self, hand: torch.Tensor) -> torch.Tensor:
        """(T, 2, 3, 3) hand frames from the palm points (wrist and 4 MCPs), by Procrustes."""
        c = self.c
        src = torch.cat([torch.zeros_like(c.finger_mcp[:, :1]), c.finger_mcp], dim=1) * c.scale
        ids = [HAND_WRIST, *(f[0] for f in FINGER_LANDMARKS)]
        dst = hand[..., ids, :] - hand[..., :1, :]
        src_c = src - src.mean(dim=1, keepdim=True)
        dst_c = dst - dst.mean(dim=2, keepdim=True)
        return procrustes_rotation(src_c.expand_as(dst_c), dst_c)

    def _finger_angles(self, local: torch.Tensor) -> torch.Tensor:
        """Limited DoFs (T, 2, 27) from canonical-hand-frame landmarks (T, 2, 21, 3) [m]."""
        c = self.c
        lo, hi = (self.t(hand_block.HAND_DOF_LIMITS[:, i]) for i in (0, 1))

        def lim(x: torch.Tensor, i: int) -> torch.Tensor:
            return x.clamp(float(lo[i]), float(hi[i]))  # the reached angle (see _clip)

        dofs: list[torch.Tensor | None] = [None] * hand_block.N_HAND_DOFS
        for f, ids in enumerate(FINGER_LANDMARKS):
            d0 = FINGER_DOF0[f]
            P = local[..., list(ids), :]  # (T, 2, 4, 3): MCP, PIP, DIP, tip
            rest = c.finger_rest.expand(*P.shape[:2], 3, 3)
            angles = self._chain_angles(rest, P, lim, (d0, d0 + 1, d0 + 2, d0 + 3, d0 + 4))
            for i, v in angles.items():
                dofs[i] = v
        # Thumb0 swings wrist -> landmark 1; the rest of the thumb like a finger.
        P = local[..., [HAND_WRIST, *HAND_THUMB], :]  # (T, 2, 5, 3)
        rest0 = c.thumb0_rest.expand(*P.shape[:2], 3, 3)
        ry0, rz0 = _swing(rest0, P[..., 1, :] - P[..., 0, :])
        ry0, rz0 = lim(ry0, _THUMB0), lim(rz0, _THUMB0 + 1)
        dofs[_THUMB0], dofs[_THUMB0 + 1] = ry0, rz0
        zero = torch.zeros_like(ry0)
        R0 = rest0 @ euler_xyz_to_matrix(torch.stack([zero, ry0, rz0], -1)) @ c.thumb01
        thumb_ids = (_THUMB1, _THUMB1 + 1, _THUMB1 + 2, _THUMB2, _THUMB3)
        for i, v in self._chain_angles(R0, P[..., 1:, :], lim, thumb_ids).items():
            dofs[i] = v
        return torch.stack(dofs, dim=-1)  # type: ignore[arg-type]

    @staticmethod
    def _chain_angles(
        rest: torch.Tensor, P: torch.Tensor, lim: Any, ids: tuple[int, int, int, int, int]
    ) -> dict[int, torch.Tensor]:
        """A 3-DoF joint then two hinges from 4 points (base, joint 2, joint 3, tip).

        The swing (ry, rz) points the first bone; the twist rx puts the hinges' common
        plane (both hinges turn about the same local z) through the two distal bones,
        taking whichever is further from the first bone's line; with |rx| < π/2 the
        hinge angles keep their sign (hyperextension stays negative).
        """
        ry, rz = _swing(rest, P[..., 1, :] - P[..., 0, :])
        ry, rz = lim(ry, ids[1]), lim(rz, ids[2])
        zero = torch.zeros_like(ry)
        R_swing = rest @ euler_xyz_to_matrix(torch.stack([zero, ry, rz], -1))
        g2 = (R_swing.transpose(-1, -2) @ (P[..., 2, :] - P[..., 1, :])[..., None])[..., 0]
        g3 = (R_swing.transpose(-1, -2) @ (P[..., 3, :] - P[..., 2, :])[..., None])[..., 0]
        off2 = g2[..., 1] ** 2 + g2[..., 2] ** 2
        off3 = g3[..., 1] ** 2 + g3[..., 2] ** 2
        g = torch.where((off2 >= off3)[..., None], g2, g3)
        gy = torch.where(g[..., 1] >= 0, g[..., 1], -g[..., 1])
        gz = torch.where(g[..., 1] >= 0, g[..., 2], -g[..., 2])
        rx = torch.where(torch.maximum(off2, off3) > PLANE_EPS, torch.atan2(gz, gy), zero)
        rx = lim(rx, ids[0])
        R = R_swing @ rot_x(rx)
        out = {ids[0]: rx, ids[1]: ry, ids[2]: rz}
        for k, i in ((2, ids[3]), (3, ids[4])):
            v = (R.transpose(-1, -2) @ (P[..., k, :] - P[..., k - 1, :])[..., None])[..., 0]
            angle = lim(torch.atan2(v[..., 1], v[..., 0]), i)
            out[i] = angle
            R = R @ rot_z(angle)
        return out

    def _polish(
        self,
        arms: torch.Tensor,
        dofs_raw: torch.Tensor,
        R_root: torch.Tensor,
        t_root: torch.Tensor,
        arm_obs: torch.Tensor,
        hand_obs: torch.Tensor,
        frame_ok: torch.Tensor,
        hand_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """LBFGS on the squared landmark error of the frames the closed form leaves more
        than :data:`POLISH_TOLERANCE` off (noise, limits). The frames' problems are
        independent, so one LBFGS over the sum of a chunk of them (at most
        ``chunk_frames``) is a batched per-frame solve; each frame keeps the polished
        values only if they lower its own error."""
        c = self.c
        kinematics = self.kinematics
        arm_limits = tuple(v.numpy() for v in (c.arm_lo, c.arm_hi, c.arm_m))
        dof_limits = tuple(v.numpy() for v in hand_block.limit_tensors(dofs_raw))

        def f64(x: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(x.detach().numpy(), dtype=np.float64)

        body_obs = f64(arm_obs.transpose(1, 2).reshape(-1, 6, 3))  # BODY_LANDMARKS rows 1..6
        hands_obs, R, t = f64(hand_obs), f64(R_root), f64(t_root)
        ok, mask = f64(frame_ok), f64(hand_mask)

        def observed(sel: np.ndarray) -> tuple[np.ndarray, ...]:
            """The frames ``sel`` of the observations, gathered once per problem."""
            return R[sel], t[sel], body_obs[sel], hands_obs[sel], ok[sel, None], mask[sel, :, None]

        def frame_errors(
            a: np.ndarray, d: np.ndarray, obs: tuple[np.ndarray, ...], gradient: bool = False
        ) -> tuple[np.ndarray, np.ndarray | None]:
            """(n,) squared error [mm²] summed over each frame's landmarks (``obs`` from
            :func:`observed`) and, if asked, the gradient of their mean w.r.t. (a, d)
            flattened."""
            R_sel, t_sel, body_sel, hands_sel, w_body, w_hand = obs
            q, dq = soft_limits(a, *arm_limits)
            dofs, ddofs = soft_limits(d, *dof_limits)
            body, hands, tape = kinematics.landmarks(q, dofs, R_sel, t_sel)
            r_body, r_hand = body[:, 1:] - body_sel, hands - hands_sel
            errors = 1e6 * (
                ((r_body**2).sum(-1) * w_body).sum(-1) + ((r_hand**2).sum(-1) * w_hand).sum((1, 2))
            )
            if not gradient:
                return errors, None
            n = a.shape[0]
            g_body = np.zeros_like(body)
            g_body[:, 1:] = 2e6 / n * r_body * w_body[..., None]
            g_hands = 2e6 / n * r_hand * w_hand[..., None]
            g_q, g_d, _, _ = kinematics.landmarks_vjp(tape, R_sel, g_body, g_hands)
            return errors, np.concatenate([(g_q * dq).ravel(), (g_d * ddofs).ravel()])

        a_all, d_all = f64(arms), f64(dofs_raw)
        worst, _ = frame_errors(a_all, d_all, observed(np.arange(a_all.shape[0])))
        sel = np.flatnonzero(worst > (1e3 * POLISH_TOLERANCE) ** 2)
        if self.iterations == 0 or sel.size == 0:
            return arms, dofs_raw
        x_arms, x_dofs = a_all[sel], d_all[sel]
        chunk = self.chunk_frames
        for start in range(0, sel.size, chunk):
            rows = slice(start, min(start + chunk, sel.size))
            obs = observed(sel[rows])
            a_shape, d_shape = x_arms[rows].shape, x_dofs[rows].shape
            n_arms = x_arms[rows].size

            def objective(
                x: np.ndarray,
                obs: tuple[np.ndarray, ...] = obs,
                shapes: tuple[tuple[int, ...], ...] = (a_shape, d_shape),
                n_arms: int = n_arms,
            ) -> tuple[float, np.ndarray]:
                a, d = x[:n_arms].reshape(shapes[0]), x[n_arms:].reshape(shapes[1])
                errors, grad = frame_errors(a, d, obs, True)
                assert grad is not None
                return float(errors.mean()), grad

            # torch.optim.LBFGS's defaults (history 100, max_eval = 1.25 max_iter), on numpy.
            result = lbfgs.minimize(
                objective,
                np.concatenate([x_arms[rows].ravel(), x_dofs[rows].ravel()]),
                max_iter=self.iterations,
                tolerance_grad=1e-9,
                tolerance_change=1e-12,
            )
            x_arms[rows] = result.x[:n_arms].reshape(a_shape)
            x_dofs[rows] = result.x[n_arms:].reshape(d_shape)
        better = frame_errors(x_arms, x_dofs, observed(sel))[0] < worst[sel]
        arms, dofs_raw = arms.clone(), dofs_raw.clone()
        keep = torch.as_tensor(sel[better])
        arms[keep] = torch.as_tensor(x_arms[better], dtype=arms.dtype)
        dofs_raw[keep] = torch.as_tensor(x_dofs[better], dtype=dofs_raw.dtype)
        return arms, dofs_raw


def _swing(rest: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(ry, rz) with ``rest · Rz(rz) · Ry(ry) · x̂`` along ``v`` (..., 3)."""
    u = (rest.transpose(-1, -2) @ v[..., None])[..., 0]
    u = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.asin((-u[..., 2]).clamp(-1.0, 1.0)), torch.atan2(u[..., 1], u[..., 0])
