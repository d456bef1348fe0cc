"""Clearance plugins: ``clearance=bilateral`` (Pinocchio + coal distances) and ``none``.

``bilateral`` measures, per frame, the distance between every left-arm and every
right-arm collision geometry (``ArmSpec.collision_links``, from the robot's URDF) with
coal through Pinocchio. Where frames are nearer than ``margin_m``, it repairs the
*trajectory*, not each frame on its own: the violating frames and ``ramp_s`` of their
neighbours on each side form a window, and the window's arm commands move by the
correction x (n, A) that solves

    min  Σ_t |x_t|² + μ Σ_t |x_{t+1} − x_t|²      (μ = (ramp_s · fps)²)
    s.t. d_kt + g_kt · (x_t − x̄_t) ≥ margin + slack   for the pairs k near the margin,
         lower ≤ q_t + x_t ≤ upper,

a quadratic programme linearised at the current correction x̄ (the distance gradients
g_kt = n_ktᵀ (J_p2 − J_p1) of coal's witness points, arm columns only), solved exactly in
its dual (a non-negative least-squares problem over the active pairs), then
re-linearised until the window is clear or the iteration budget is spent (sequential
quadratic programming with a trust region on the joint change, which doubles after a
cut-short step that improved the window and halves after one that did not). The
smoothness term is the point: a frame-by-frame repair pushes neighbouring frames to
unrelated poses (on the G1's ``asl_house`` the P95 joint step went from 5 to 13°/frame),
while this correction rises and decays over ``ramp_s`` so the velocity limits that follow
barely touch it. Frames outside the windows keep their pose exactly.

Cost: a frame that clears the margin costs one C++ call (placements, an AABB test per
pair and, behind it, coal's collision query with the margin as its security margin),
and reports the margin as its closest distance, a lower bound; the exact distances,
several times dearer, are queried only for frames nearer than the margin, and the
distance gradients (Jacobians and witness points) only for the active pairs of the
frames in a window. ``benchmarks/clearance.py`` measures each cost per robot.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, between, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.clearance import ClearanceAdjuster, ClearanceResult
from retarget_framework.types import BoolArray, FloatArray, IntArray, RobotTrajectory
from retarget_plugins.clearance.arm_geometry import ArmGeometry

SLACK_M = 2e-3  # aim this far beyond the margin so one linearised step clears it [m]
ACTIVE_BAND_M = 0.01  # pairs this close to the margin enter the linearisation [m]
# ... but at most this many of a frame, the nearest: neighbouring links' hulls near one
# contact give nearly parallel rows, which make the dual ill-conditioned and its NNLS
# slow (on the G1's ``crossed`` workload of benchmarks/clearance.py, solved this way
# alone, the capped dual is several times faster and leaves fewer frames closer than the
# margin; "Measured" there). A pair left out and still too close enters at the next
# re-linearisation, where it is among the nearest; a window this does not clear is
# solved again with every pair (as the demo's high_camera_work needs on the G1), so the
# saving is where the nearest pairs suffice.
MAX_PAIRS_PER_FRAME = 3
MAX_STEP_RAD = 0.15  # trust region: largest joint change of a first SQP step [rad]
MAX_RADIUS_RAD = 0.3  # ... which grows up to this after steps that worked [rad]
MIN_RADIUS_RAD = 0.04  # ... and shrinks down to this after steps that did not [rad]
GRADIENT_EPS = 1e-9  # below this a distance gradient norm is zero (no arm joint moves it)
RAMP_REACH = 3.0  # a window extends this many ramp lengths beyond its violating frames
DUAL_REGULARISATION = 1e-10  # relative ridge on the dual's Hessian (redundant pairs)
log = logging.getLogger(__name__)


@ranges(
    margin_m=between(0.0, 0.5, "a gap between the arms [m]"),
    max_iterations=at_least(0, "SQP iterations per window; 0 = check only"),
    ramp_s=between(0.0, 5.0, "the correction's fade [s]; 0 = per frame"),
)
@dataclass
class BilateralClearanceConfig:
    """Schema of ``clearance=bilateral``.

    Attributes:
        margin_m: smallest allowed distance between left- and right-arm geometry [m].
        max_iterations: linearised (SQP) steps per window before its remaining frames are
            called infeasible.
        ramp_s: how long a correction takes to fade into the neighbouring frames [s]; the
            smoothness weight is (ramp_s · fps)² frames². 0 repairs each frame alone.
    """

    _target_: str = "retarget_plugins.clearance.bilateral.BilateralClearance"
    margin_m: float = 0.02
    max_iterations: int = 20
    ramp_s: float = 0.15


@dataclass
class NoClearanceConfig:
    _target_: str = "retarget_plugins.clearance.bilateral.NoClearance"


class BilateralClearance(ClearanceAdjuster):
    """Keeps the arms ``margin_m`` apart by minimal joint changes (module docstring)."""

    def __init__(
        self, margin_m: float = 0.02, max_iterations: int = 20, ramp_s: float = 0.15
    ) -> None:
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"clearance.margin_m must be a distance >= 0 [m], got {margin_m}")
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ConfigError(
                f"clearance.max_iterations must be an integer >= 1, got {max_iterations}"
            )
        if not (np.isfinite(ramp_s) and ramp_s >= 0):
            raise ConfigError(f"clearance.ramp_s must be a duration >= 0 [s], got {ramp_s}")
        self.margin_m = float(margin_m)
        self.max_iterations = int(max_iterations)
        self.ramp_s = float(ramp_s)

    @staticmethod
    @functools.lru_cache(maxsize=4)
    def geometry(robot: RobotKinematics) -> ArmGeometry:
        """The arms' collision model of ``robot``, built once per robot and kept."""
        return ArmGeometry(robot)

    def pair_distances(
        self, robot: RobotKinematics, commands: FloatArray, below: float = np.inf
    ) -> FloatArray:
        """Per-pair distances (P,) [m] of one frame's commands, without gradients (the
        check every frame needs, where the gradients cost far more; see
        ``benchmarks/clearance.py``, "Measured"): exact below ``below`` and for the
        nearest pair, a lower bound elsewhere (:meth:`ArmGeometry.distances`; the default
        ``inf``: every pair exact)."""
        return self.geometry(robot).distances(robot, robot.configuration(commands), below)

    def distances(
        self, robot: RobotKinematics, commands: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Per-pair distances (P,) [m] and their gradients (P, A) w.r.t. the arm commands."""
        configuration = robot.configuration(commands)
        d = self.geometry(robot).distances(robot, configuration, np.inf)
        return d, self._gradients(robot, configuration, np.ones(d.shape, dtype=bool))

    def _gradients(
        self, robot: RobotKinematics, configuration: FloatArray, pairs: BoolArray
    ) -> FloatArray:
        """(P, A) distance gradients of the ``pairs`` (P,) (other rows zero) from the
        witness points of the last distance query, which must be of the same full
        ``configuration`` (nq,): reusing that query (not repeating it) keeps coal's warm-started GJK
        on the same sequence of queries whether or not gradients are needed."""
        import pinocchio as pin

        geo = self.geometry(robot)
        pin.computeJointJacobians(robot.model, robot.data, configuration)
        grad = np.zeros((len(geo.pairs), robot.arm_dof))
        # (6, A) arm columns of each parent joint's Jacobian and its origin [m], fetched
        # once per call: a frame's nearest pairs share links.
        jacobians: dict[int, tuple[FloatArray, FloatArray]] = {}
        for k in np.flatnonzero(pairs).tolist():
            g1, g2 = geo.pairs[k]
            res = geo.results[k]
            p1, p2 = np.asarray(res.getNearestPoint1()), np.asarray(res.getNearestPoint2())
            # coal's witness points satisfy p2 − p1 = d · normal, with the normal (o1 -> o2)
            # the direction that separates the shapes: apart (d > 0) it is p2 − p1, while
            # penetrating (d < 0) p2 − p1 points the other way, into the overlap (using it
            # there turned the gradient's sign and pushed crossed arms deeper); touching,
            # the points coincide and only the normal is defined.
            n = np.asarray(res.normal, dtype=np.float64)
            norm = np.linalg.norm(n)
            if norm > 1e-9:
                n = n / norm
            else:
                d = float(res.min_distance)
                n = (p2 - p1) / d if abs(d) > 1e-12 else n
            row = np.zeros(robot.arm_dof)
            for sign, g, p in ((-1.0, g1, p1), (1.0, g2, p2)):
                joint = geo.parent_joints[g]
                if joint not in jacobians:
                    J = pin.getJointJacobian(
                        robot.model, robot.data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
                    )
                    origin = np.asarray(robot.data.oMi[joint].translation)
                    jacobians[joint] = (np.asarray(J)[:, robot.arm_v_index], origin)
                J, origin = jacobians[joint]
                # n · v_p with v_p = v_o + ω × r (r = p − origin): n · (ω × r) = ω · (r × n).
                r = p - origin
                r_cross_n = np.array(  # np.cross's overhead dwarfs two 3-vectors
                    [
                        r[1] * n[2] - r[2] * n[1],
                        r[2] * n[0] - r[0] * n[2],
                        r[0] * n[1] - r[1] * n[0],
                    ]
                )
                row += sign * (n @ J[:3] + r_cross_n @ J[3:])
            grad[k] = row
        return grad

    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:

        T = trajectory.frames
        q = trajectory.q.copy()
        geo = self.geometry(robot)
        configurations = frame_configurations(robot, q)  # (T, nq), vectorised over frames
        closest = np.array([geo.closest(robot, c, self.margin_m) for c in configurations])
        ramp_frames = self.ramp_s * trajectory.fps
        reach = int(np.ceil(RAMP_REACH * ramp_frames))
        for a, b in _windows(closest < self.margin_m, reach):
            window = (robot, q[a:b], ramp_frames, a == 0, b == T)
            correction, closest[a:b] = self._repair_window(*window, MAX_PAIRS_PER_FRAME)
            if (closest[a:b] < self.margin_m).any():
                # Not cleared with the nearest pairs alone: once more with every pair
                # near the margin, keeping whichever leaves fewer frames too close.
                full, full_closest = self._repair_window(*window, None)
                if _score(full_closest, self.margin_m) < _score(closest[a:b], self.margin_m):
                    correction, closest[a:b] = full, full_closest
            q[a:b, : robot.arm_dof] += correction
        adjusted = np.any(q != trajectory.q, axis=1)
        infeasible = closest < self.margin_m
        notes = []
        if adjusted.any():
            notes.append(
                f"clearance: {int(adjusted.sum())} frame(s) adjusted to keep the arms "
                f"{self.margin_m * 1000:.0f} mm apart"
                + (f", {int(infeasible.sum())} still closer" if infeasible.any() else "")
            )
        return ClearanceResult(
            trajectory=dataclasses.replace(trajectory, q=q),
            adjusted=adjusted,
            infeasible=infeasible,
            min_distance_m=closest,
            notes=tuple(notes),
        )

    def _repair_window(
        self,
        robot: RobotKinematics,
        commands: FloatArray,
        ramp_frames: float,
        free_start: bool,
        free_end: bool,
        max_pairs: int | None,
    ) -> tuple[FloatArray, FloatArray]:
        """The smooth correction (n, A) [rad] of one window's commands (n, C) and the
        closest distance (n,) [m] of each corrected frame (module docstring). The best
        iterate is returned (fewest frames closer than the margin, then the largest
        closest distance): where the margin cannot be reached, the window keeps the
        correction closest to clear instead of wherever the last step led."""
        n, A = commands.shape[0], robot.arm_dof
        smoothness = _smoothness_bands(n, ramp_frames**2, free_start, free_end)
        low = np.minimum(robot.arm_lower - commands[:, :A], 0.0)  # (n, A) bounds on x
        high = np.maximum(robot.arm_upper - commands[:, :A], 0.0)
        x = np.zeros((n, A))
        best_x, best_closest, best_score = x, np.full(n, -np.inf), (n + 1, np.inf)
        bound_rows: set[tuple[int, int, float]] = set()  # (frame, joint, ±1) held bounds
        identity = np.eye(A)
        # The trust region grows after a step it cut short that improved the window (the
        # linearisation held that far) and shrinks after a step that did not.
        radius, truncated = MAX_STEP_RAD, False
        for iteration in range(self.max_iterations + 1):
            frames, rows, rhs, closest = self._linearise(robot, commands, x, max_pairs)
            score = _score(closest, self.margin_m)
            if score < best_score:
                best_x, best_closest, best_score = x.copy(), closest, score
                if truncated:
                    radius = min(2.0 * radius, MAX_RADIUS_RAD)
            elif iteration > 0:
                radius = max(0.5 * radius, MIN_RADIUS_RAD)
            if score[0] == 0 or iteration == self.max_iterations or not frames:
                break
            x_new = x
            # Joint bounds join as rows while the solution leaves the joint range (each
            # pass adds at least one; A passes cover a frame's every joint).
            for _ in range(A):
                F = np.array(frames + [f for f, _, _ in bound_rows], dtype=np.intp)
                G = np.array(rows + [sign * identity[j] for _, j, sign in bound_rows]).reshape(
                    len(F), A
                )
                r = np.array(
                    rhs + [low[f, j] if sign > 0 else -high[f, j] for f, j, sign in bound_rows]
                )
                x_new = _solve_dual(smoothness, F, G, r, n)
                outside = {(int(f), int(j), 1.0) for f, j in np.argwhere(x_new < low - 1e-12)}
                outside |= {(int(f), int(j), -1.0) for f, j in np.argwhere(x_new > high + 1e-12)}
                if outside <= bound_rows:
                    break
                bound_rows |= outside
            step = np.clip(x_new, low, high) - x
            largest = float(np.abs(step).max())
            truncated = largest > radius
            x = x + step * min(1.0, radius / max(largest, 1e-12))
        return best_x, best_closest

    def _linearise(
        self, robot: RobotKinematics, commands: FloatArray, x: FloatArray, max_pairs: int | None
    ) -> tuple[list[int], list[FloatArray], list[float], FloatArray]:
        """The active constraints of the window at correction ``x``: for every pair within
        ``ACTIVE_BAND_M`` of the margin (at most the ``max_pairs`` nearest of a frame; None:
        all), its frame, gradient row (A,) and right-hand side ``margin + slack − d +
        g·x_t``; and every frame's closest distance (n,) [m], exact where it is nearer than
        margin + band (elsewhere that distance, a lower bound)."""
        A = robot.arm_dof
        geo = self.geometry(robot)
        band = self.margin_m + ACTIVE_BAND_M
        frames: list[int] = []
        rows: list[FloatArray] = []
        rhs: list[float] = []
        closest = np.empty(commands.shape[0])
        for t in range(commands.shape[0]):
            cmd = commands[t].copy()
            cmd[:A] += x[t]
            configuration = robot.configuration(cmd)
            if geo.clear_of(robot, configuration, band):
                closest[t] = band  # a lower bound: no pair is active
                continue
            d = geo.distances(robot, configuration, below=band)
            closest[t] = d.min()
            active = d < band
            if not active.any():
                continue
            if max_pairs is not None and active.sum() > max_pairs:
                active = np.zeros_like(active)
                active[np.argsort(d, kind="stable")[:max_pairs]] = True
            grad = self._gradients(robot, configuration, active)
            for k in np.flatnonzero(active).tolist():
                if np.linalg.norm(grad[k]) > GRADIENT_EPS:
                    frames.append(t)
                    rows.append(grad[k])
                    rhs.append(self.margin_m + SLACK_M - d[k] + float(grad[k] @ x[t]))
        return frames, rows, rhs, closest

    def __repr__(self) -> str:
        return (
            f"BilateralClearance(margin_m={self.margin_m}, "
            f"max_iterations={self.max_iterations}, ramp_s={self.ramp_s})"
        )


def _score(closest: FloatArray, margin_m: float) -> tuple[int, float]:
    """Order of a window's outcomes, lower is better: frames closer than the margin, then
    minus the closest distance."""
    return int((closest < margin_m).sum()), -float(closest.min())


def _windows(violating: BoolArray, reach: int) -> list[tuple[int, int]]:
    """[a, b) frame ranges: the runs of ``violating`` (T,) frames, each extended by
    ``reach`` frames on both sides (clipped to the trajectory), overlapping ones merged."""
    T = violating.shape[0]
    windows: list[tuple[int, int]] = []
    for t in np.flatnonzero(violating).tolist():
        a, b = max(t - reach, 0), min(t + reach + 1, T)
        if windows and a <= windows[-1][1]:
            windows[-1] = (windows[-1][0], b)
        else:
            windows.append((a, b))
    return windows


def _smoothness_bands(n: int, weight: float, free_start: bool, free_end: bool) -> FloatArray:
    """(2, n) upper banded form (``scipy.linalg.solveh_banded``) of M = I + weight·L, the
    Hessian of Σ|x_t|² + weight Σ|x_{t+1} − x_t|² per joint. L is the path graph's
    Laplacian with the frames beyond the window held at x = 0 (the correction fades to
    nothing at a window's edge), except at the trajectory's own ends (``free_*``)."""
    diag = np.full(n, 1.0 + 2.0 * weight)
    if free_start:
        diag[0] -= weight
    if free_end:
        diag[-1] -= weight
    bands = np.zeros((2, n))
    bands[0, 1:] = -weight
    bands[1] = diag
    return bands


def _solve_dual(
    bands: FloatArray, frames: IntArray, G: FloatArray, r: FloatArray, n: int
) -> FloatArray:
    """The minimiser x (n, A) of ½ Σ_j x[:, j]ᵀ M x[:, j] subject to G_k · x[frames_k] ≥ r_k,
    from its dual: x = M⁻¹ Σ_k λ_k e_{frames_k} G_kᵀ with λ ≥ 0 minimising
    ½ λᵀ Q λ − rᵀλ, Q_kl = (M⁻¹)_{frames_k frames_l} G_k·G_l, as the non-negative least
    squares problem min |Rλ − R⁻ᵀ r| (Q = RᵀR)."""
    from scipy.linalg import cho_factor, solve_triangular, solveh_banded
    from scipy.optimize import nnls

    used, inverse = np.unique(frames, return_inverse=True)
    unit = np.zeros((n, used.shape[0]))
    unit[used, np.arange(used.shape[0])] = 1.0
    # (n, U) the columns of M⁻¹ at the used frames (LAPACK's banded solver refuses n = 1).
    m_inv = solveh_banded(bands, unit) if n > 1 else unit / bands[1, 0]
    Q = m_inv[used][np.ix_(inverse, inverse)] * (G @ G.T)
    Q += DUAL_REGULARISATION * max(float(np.trace(Q)) / Q.shape[0], 1e-12) * np.eye(Q.shape[0])
    R, _ = cho_factor(Q, lower=False)
    R = np.triu(R)
    lam, _ = nnls(R, solve_triangular(R, r, trans="T"), maxiter=50 * Q.shape[0])
    scatter = np.zeros((used.shape[0], G.shape[1]))
    np.add.at(scatter, inverse, lam[:, None] * G)
    return m_inv @ scatter


def frame_configurations(robot: RobotKinematics, commands: FloatArray) -> FloatArray:
    """(T, nq) :meth:`RobotKinematics.configuration` of every frame's commands (T, C) at
    once (the same assignments in the same order, so the same values)."""
    import pinocchio as pin

    q = np.tile(np.asarray(pin.neutral(robot.model), dtype=np.float64), (commands.shape[0], 1))
    for name, qi in robot.locked_q_index.items():
        q[:, qi] = robot.description.locked[name]
    q[:, robot.command_q_index] = commands
    for qi, qd, mimic in robot.mimic_q_index:
        q[:, qi] = mimic.multiplier * q[:, qd] + mimic.offset
    return q


class NoClearance(ClearanceAdjuster):
    """Hands the trajectory on unchanged and measures nothing."""

    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:
        T = trajectory.frames
        return ClearanceResult(
            trajectory=trajectory,
            adjusted=np.zeros(T, dtype=bool),
            infeasible=np.zeros(T, dtype=bool),
            min_distance_m=np.full(T, np.nan),
        )


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "clearance",
            "bilateral",
            BilateralClearanceConfig,
            "keep left- and right-arm collision geometry a margin apart (Pinocchio + coal)",
        ),
        ConfigEntry("clearance", "none", NoClearanceConfig, "no cross-arm clearance check"),
    ]
