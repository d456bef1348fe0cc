"""The start library: seeded joint-space samples per robot, and the starts each frame's
stages take from it (stage 1's arms, the palm stage's wrists)."""

from __future__ import annotations

import numpy as np

from retarget_framework.geometry import unit
from retarget_framework.ik.schedule import TIE_BREAK_PER_RAD2
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import FrameTargets
from retarget_framework.types import N_HANDS, FloatArray, GeometricTargets

DISTAL_DISTINCT_RAD = 0.5  # palm-stage starts at least this far apart (max wrist joint gap)
DISTAL_CANDIDATES = 64  # library entries nearest the palm target searched for alternatives


class StartLibrary:
    """Seeded samples of each arm's joint space with their geometry, for initialization.

    The paper evaluates several initialization candidates per frame. Random
    perturbations of the reference miss the right shoulder branch when the target is far
    from it, so candidates come from a library instead: ``size`` joint samples per side,
    drawn once per robot (the same for every frame, so frames stay independent and
    deterministic), with their segment directions and wrist-to-palm rotations. A frame's
    candidates are the reference plus the library entries nearest its targets.
    """

    def __init__(self, objective: FrameObjective, size: int, seed: int) -> None:
        robot = objective.robot
        rng = np.random.default_rng(seed)
        q_ref = robot.reference_commands[: robot.arm_dof]
        samples = rng.uniform(robot.arm_lower, robot.arm_upper, size=(size, robot.arm_dof))
        # Library configurations: proximal and distal joints sampled, so one FK pass gives
        # both the arm geometry and the wrist-to-palm rotation of every sample.
        self.q = samples
        self.q_ref = q_ref
        feats = robot.features_batch(samples)
        self.upper_arm = unit(feats.elbow - feats.shoulder)  # (S, H, 3)
        self.forearm = unit(feats.wrist - feats.elbow)
        self.elbow_rel = feats.elbow - feats.shoulder  # (S, H, 3) [m]
        self.wrist_rel = feats.wrist - feats.shoulder
        self._sq_upper_arm = np.sum(self.upper_arm**2, axis=-1)  # (S, H)
        self._sq_forearm = np.sum(self.forearm**2, axis=-1)
        self._sq_elbow_rel = np.sum(self.elbow_rel**2, axis=-1)
        self._sq_wrist_rel = np.sum(self.wrist_rel**2, axis=-1)
        wrist_rot = robot.frame_rotations_batch(samples, "wrist")  # (S, H, 3, 3)
        self.wrist_to_palm = np.swapaxes(wrist_rot, -1, -2) @ feats.palm_rotation
        self.shoulder_ref = robot.reference_features.shoulder  # (H, 3)
        self.objective = objective
        self.side_mask = objective.side_mask
        self.proximal = objective.proximal
        # Tie-break toward the reference so equivalent branches are chosen consistently.
        self.ref_distance = np.sum((samples - q_ref) ** 2, axis=1) * TIE_BREAK_PER_RAD2

    def proximal_starts(self, ft: FrameTargets, count: int) -> FloatArray:
        """(n ≤ count, A): the reference, then the nearest library arms, both sides."""

        def one(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a[None]

        order = self._nearest(
            one(ft.upper_arm),
            one(ft.forearm),
            one(ft.elbow_position),
            one(ft.wrist_position),
            count - 1,
            1,
        )
        return self._starts(order, ft.active[None], count)[0]

    def proximal_starts_batch(
        self, targets: GeometricTargets, count: int, start: int = 0, stop: int | None = None
    ) -> FloatArray:
        """:meth:`proximal_starts` of frames ``start:stop`` at once: (T, count, A)."""
        frames = slice(start, targets.frames if stop is None else stop)

        def part(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a[frames]

        order = self._nearest(
            part(targets.upper_arm_dir_robot),
            part(targets.forearm_dir_robot),
            part(targets.elbow_position_robot),
            part(targets.wrist_position_robot),
            count - 1,
            frames.stop - frames.start,
        )
        return self._starts(order, targets.active[frames], count)

    def _nearest(
        self,
        upper_arm: FloatArray | None,
        forearm: FloatArray | None,
        elbow: FloatArray | None,
        wrist: FloatArray | None,
        k: int,
        T: int,
    ) -> np.ndarray:
        """Library indices (T, k, H) of the k entries nearest each frame's targets (T, H, ·),
        nearest first; ties keep library order.

        ||l - t||² = |l|² - 2 l·t + |t|²: one matrix product per term instead of a (T, S, H, 3)
        difference, and |t|² is dropped (the same for every entry of a frame and side).
        """
        w = self.objective.weights
        terms = (
            (w.upper_arm, self._sq_upper_arm, self.upper_arm, upper_arm),
            (w.forearm, self._sq_forearm, self.forearm, forearm),
            (
                w.position,
                self._sq_elbow_rel,
                self.elbow_rel,
                None if elbow is None else elbow - self.shoulder_ref,
            ),
            (
                w.position,
                self._sq_wrist_rel,
                self.wrist_rel,
                None if wrist is None else wrist - self.shoulder_ref,
            ),
        )
        present = [(lam, sq, lib, tgt) for lam, sq, lib, tgt in terms if tgt is not None]
        S = self.q.shape[0]
        k = max(0, min(k, S))
        order = np.zeros((T, k, N_HANDS), dtype=np.int64)
        if k == 0:
            return order
        for h in range(N_HANDS):
            # Per side, every present term in one (T, 3m) @ (3m, S) product.
            const = self.ref_distance + sum(lam * sq[:, h] for lam, sq, _, _ in present)
            if present:
                lib = np.concatenate([lam * lib[:, h] for lam, _, lib, _ in present], axis=1)
                tgt = np.concatenate([tgt[:, h] for _, _, _, tgt in present], axis=1)
                cost = const[None, :] - 2.0 * (tgt @ lib.T)  # (T, S)
            else:
                cost = np.broadcast_to(const, (T, S))
            order[:, :, h] = nearest_entries(cost, k)
        return order

    def _starts(self, order: np.ndarray, active: np.ndarray, count: int) -> FloatArray:
        """(T, count, A) from library orders (T, S, H) and active arms (T, H)."""
        T = order.shape[0]
        starts = np.broadcast_to(self.q_ref, (T, count, self.q_ref.size)).copy()
        for side in range(N_HANDS):
            cols = np.flatnonzero(self.side_mask[side] & self.proximal)
            rows = np.flatnonzero(active[:, side])
            sub = starts[rows]
            sub[:, 1:, cols] = self.q[order[rows, :, side]][..., cols]
            starts[rows] = sub
        return starts

    def best_distal(self, q: FloatArray, ft: FrameTargets) -> FloatArray:
        """``q`` with each active side's distal joints set to the library entry whose
        wrist-to-palm rotation is nearest the one the palm target needs."""
        return self.distal_starts(q, ft, 1)[0]

    def distal_scores(
        self, wrist_rot: FloatArray, palm_rotation: FloatArray, side: int
    ) -> FloatArray:
        """(S,) rank of every library entry's wrist-to-palm rotation against the one the
        palm target ``palm_rotation`` (3, 3) needs from wrist rotation ``wrist_rot`` (3, 3):
        ||A - B||_F² = 6 - 2 tr(AᵀB), so the negative trace, plus the reference tie-break."""
        needed = wrist_rot.T @ palm_rotation
        return -np.einsum("ij,sij->s", needed, self.wrist_to_palm[:, side]) + self.ref_distance

    def distal_starts(self, q: FloatArray, ft: FrameTargets, count: int) -> list[FloatArray]:
        """Up to ``count`` starts for the palm stage from ``q`` (A,).

        The first is :meth:`best_distal`'s: each active side's wrist joints from the
        nearest library entry, where that fits the palm better than ``q`` already does.
        The others take each side's next library entry (among the
        :data:`DISTAL_CANDIDATES` nearest) at least :data:`DISTAL_DISTINCT_RAD` from the
        entries already used: a wrist near its pitch
        singularity has a valley of equivalent roll/yaw pairs, and the descent from one
        end of it can stop at a joint limit while the other end reaches the target.
        """
        wrist_rot = self.objective.rotations(q, "wrist")  # (H, 3, 3)
        first = q.copy()
        picks: list[list[int]] = [[] for _ in range(N_HANDS)]
        orders: list[np.ndarray | None] = [None] * N_HANDS
        for side in range(N_HANDS):
            if not ft.active[side] or ft.palm_weight[side] <= 0.0:
                continue
            order = nearest_entries(
                self.distal_scores(wrist_rot[side], ft.palm_rotation[side], side)[None]
            )[0]
            orders[side] = order
            picks[side].append(int(order[0]))
            cols = self.side_mask[side] & ~self.proximal
            candidate = first.copy()
            candidate[cols] = self.q[int(order[0]), cols]
            keep = self.objective.cost(first, ft, ("palm",))
            if self.objective.cost(candidate, ft, ("palm",)) < keep:
                first = candidate
        starts = [first]
        for _ in range(count - 1):
            alternative = first.copy()
            changed = False
            for side in range(N_HANDS):
                ranked = orders[side]
                if ranked is None:
                    continue
                cols = self.side_mask[side] & ~self.proximal
                used = self.q[picks[side]][:, cols]  # (k, d)
                gaps = np.max(np.abs(self.q[ranked][:, cols][:, None] - used[None]), axis=-1)
                distinct = np.flatnonzero(np.all(gaps > DISTAL_DISTINCT_RAD, axis=1))
                if distinct.size == 0:
                    continue
                entry = int(ranked[distinct[0]])
                picks[side].append(entry)
                alternative[cols] = self.q[entry, cols]
                changed = True
            if not changed:
                break
            starts.append(alternative)
        return starts


def nearest_entries(score: FloatArray, count: int = DISTAL_CANDIDATES) -> np.ndarray:
    """(N, k ≤ count) library indices of the lowest scores of (N, S), lowest first, ties
    by index: the ranking both the per-frame and the batched solvers use."""
    N, S = score.shape
    k = min(count, S)
    if k < S:
        part = np.argpartition(score, k - 1, axis=1)[:, :k]  # unordered
        part.sort(axis=1)  # index order first, so the stable sort breaks ties by index
    else:
        part = np.broadcast_to(np.arange(S), (N, S)).copy()
    rank = np.argsort(np.take_along_axis(score, part, axis=1), axis=1, kind="stable")
    return np.take_along_axis(part, rank, axis=1)
