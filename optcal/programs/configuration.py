"""Which joint solution a controller picks for a Cartesian target, and the arm bits.

A TCP pose has several joint solutions (arm branches, and revolute joints shifted by full
turns). The controllers pick one by a rule:

- URScript (``movej(p[...])`` and friends): the solution nearest to the current joints;
  optcal takes the previous target of the program (in text order), or the robot's home
  (all joints at zero, clipped into the limits) for the first one (``Nearest``).
- KRL PTP with Status and Turn (``KukaStatusTurn``): Turn bit i set means axis i+1 is
  negative; Status bit 0 the overhead area (the wrist centre behind axis 1: negative x in
  the A1 coordinate system, the base frame turned with axis 1), bit 1 ``A3 >= phi`` (the
  elbow on the side that axis 3 turns to from the stretched arm), bit 2 axis 5 negative
  (``-180 <= A5 < 0`` or ``A5 >= 180``). Without S/T (FRAME targets, POS without them) and
  for LIN/CIRC motions (which keep the current configuration) the nearest solution.
- RAPID with ``confdata [cf1, cf4, cf6, cfx]`` (``AbbConfiguration``): cf1, cf4, cf6 the
  quadrants of axes 1, 4 and 6 (``floor(angle / 90 deg)``), cfx = 4 (wrist centre behind
  axis 1) + 2 (wrist centre behind the lower arm, i.e. ``A3 < phi``) + 1 (axis 5 negative).

Axis i is joint i of the robot file, in degrees: the robot file's joint values must be the
controller's (the same zero and sense). The wrist centre is the origin of frame 5 (where the
axes of a spherical wrist meet). Solutions are found by a multi-start damped Newton
(``optcal.model.ik.solve_ik``) on the nominal robot from deterministic Halton seeds, the previous
joints and the home, then shifted by full turns within the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optcal.compensate import base_frame_parameters
from optcal.model.ik import solve_ik
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot

SEEDS = 32  # Halton starts per target, in the box the rule narrows
MAX_ITER = 60  # damped Newton iterations (a start that has not converged by then is dropped)
SAME_SOLUTION = 1e-6  # rad: two solutions closer than this in every joint are one
# deg: a joint this near a sign or quadrant boundary counts on both sides (written targets
# are rounded: a pose taught at A4 = 0 may solve to A4 = -0.0001 deg)
BOUNDARY_DEG = 0.01


@dataclass(frozen=True)
class Nearest:
    """The solution nearest to the previous joints."""

    def joint_ok(self, j: int, deg: float) -> bool:
        return True

    def arm_ok(self, behind: bool, forward: bool) -> bool:
        return True

    def seed_range(self, j: int) -> tuple[float, float]:
        return -math.inf, math.inf

    def __str__(self) -> str:
        return "nearest to the previous target"


@dataclass(frozen=True)
class KukaStatusTurn:
    """KRL Status and Turn (either may be None: not given)."""

    status: int | None
    turn: int | None

    def joint_ok(self, j: int, deg: float) -> bool:
        sides = (deg - BOUNDARY_DEG, deg + BOUNDARY_DEG)
        if self.turn is not None and j < 6 and \
                all(bool(self.turn >> j & 1) != (d < 0) for d in sides):
            return False
        if self.status is not None and j == 4 and \
                all(bool(self.status >> 2 & 1) != a5_bit(d) for d in sides):
            return False
        return True

    def arm_ok(self, behind: bool, forward: bool) -> bool:
        if self.status is None:
            return True
        return bool(self.status & 1) == behind and bool(self.status >> 1 & 1) == forward

    def seed_range(self, j: int) -> tuple[float, float]:
        if self.turn is None or j >= 6:
            return -math.inf, math.inf
        return (-math.inf, 0.0) if self.turn >> j & 1 else (0.0, math.inf)

    def __str__(self) -> str:
        parts = [] if self.status is None else [f"S {self.status}"]
        parts += [] if self.turn is None else [f"T {self.turn}"]
        return " ".join(parts)


@dataclass(frozen=True)
class AbbConfiguration:
    """RAPID confdata."""

    cf1: int
    cf4: int
    cf6: int
    cfx: int

    def joint_ok(self, j: int, deg: float) -> bool:
        sides = (deg - BOUNDARY_DEG, deg + BOUNDARY_DEG)
        quadrant = {0: self.cf1, 3: self.cf4, 5: self.cf6}.get(j)
        if quadrant is not None and all(math.floor(d / 90.0) != quadrant for d in sides):
            return False
        if j == 4 and all(bool(self.cfx & 1) != (d < 0) for d in sides):
            return False
        return True

    def arm_ok(self, behind: bool, forward: bool) -> bool:
        return bool(self.cfx >> 2 & 1) == behind and bool(self.cfx >> 1 & 1) == (not forward)

    def seed_range(self, j: int) -> tuple[float, float]:
        quadrant = {0: self.cf1, 3: self.cf4, 5: self.cf6}.get(j)
        if quadrant is not None:
            return math.radians(90.0 * quadrant - 1.0), math.radians(90.0 * quadrant + 91.0)
        if j == 4:
            return (-math.inf, 0.0) if self.cfx & 1 else (0.0, math.inf)
        return -math.inf, math.inf

    def __str__(self) -> str:
        return f"cf [{self.cf1}, {self.cf4}, {self.cf6}, {self.cfx}]"


Rule = Nearest | KukaStatusTurn | AbbConfiguration


def a5_bit(deg: float) -> bool:
    """KRL Status bit 2 for axis 5 at ``deg``."""
    return -180.0 <= deg < 0.0 or deg >= 180.0


def arm_bits(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(behind axis 1, elbow forward ``A3 >= phi``) per configuration, q (N, n) rad.

    Behind: the wrist centre's x in the A1 frame is negative (it is the wrist centre of the
    same joints with joint 1 at zero, in the base frame). Forward: moving axis 3 positively
    brings the wrist centre nearer to axis 2 (the arm is past the stretched position)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    model = model_for(robot)
    p = base_frame_parameters(robot)
    at_zero = q.copy()
    at_zero[:, 0] = 0.0
    behind = model.frame_origins(at_zero, p)[:, 5, 0] < 0.0
    eps = 1e-6
    up, down = q.copy(), q.copy()
    up[:, 2] += eps
    down[:, 2] -= eps
    o_up, o_down = model.frame_origins(up, p), model.frame_origins(down, p)
    reach_up = np.linalg.norm(o_up[:, 5] - o_up[:, 2], axis=1)
    reach_down = np.linalg.norm(o_down[:, 5] - o_down[:, 2], axis=1)
    return behind, reach_up <= reach_down


def kuka_status_turn(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """KRL Status (bits 0-2) and Turn (bits 0-5) of joint values q (N, 6) rad."""
    q = np.atleast_2d(q)
    deg = np.degrees(q)
    behind, forward = arm_bits(robot, q)
    a5 = np.array([a5_bit(v) for v in deg[:, 4]])
    status = behind.astype(int) + 2 * forward.astype(int) + 4 * a5.astype(int)
    turn = ((deg[:, :6] < 0) * (1 << np.arange(6))).sum(axis=1)
    return status, turn


def abb_confdata(robot: Robot, q: np.ndarray) -> np.ndarray:
    """RAPID [cf1, cf4, cf6, cfx] of joint values q (N, 6) rad, (N, 4) ints."""
    q = np.atleast_2d(q)
    deg = np.degrees(q)
    behind, forward = arm_bits(robot, q)
    cfx = 4 * behind.astype(int) + 2 * (~forward).astype(int) + (deg[:, 4] < 0).astype(int)
    quadrants = np.floor(deg[:, [0, 3, 5]] / 90.0).astype(int)
    return np.column_stack([quadrants, cfx])


def home(robot: Robot) -> np.ndarray:
    """All joints at zero, clipped into the limits (internal units)."""
    lo, hi = robot.joint_limits()
    return np.clip(np.zeros(robot.n_joints), lo, hi)


def solution_sets(robot: Robot, T_flange: np.ndarray, rules: list[Rule],
                  starts: np.ndarray | None = None) -> list[np.ndarray]:
    """Every joint solution found (within the limits) of each flange pose.

    Parameters
    ----------
    T_flange : (N, 4, 4) flange poses in the base frame (mm).
    rules : N rules; each narrows the box its Halton starts are drawn from (the signs and
        quadrants it fixes), the solver itself works within the joint limits.
    starts : (N, m, n) extra starting joints per pose (rad), e.g. the previous target.

    Returns
    -------
    A list of N arrays (k_i, n) of distinct solutions (rad), each revolute joint wrapped into
    (-pi, pi]; ``choose`` shifts them by full turns and picks one.
    """
    T_flange = np.asarray(T_flange, dtype=float).reshape(-1, 4, 4)
    N, n = len(T_flange), robot.n_joints
    if N == 0:
        return []
    lo, hi = robot.joint_limits()
    box_lo = np.where(np.isfinite(lo), lo, -np.pi)
    box_hi = np.where(np.isfinite(hi), hi, np.pi)
    unit = halton(SEEDS, n)
    seeds = np.empty((N, SEEDS, n))
    for k, rule in enumerate(rules):
        ranges = np.array([rule.seed_range(j) for j in range(n)])
        a = np.clip(ranges[:, 0], box_lo, box_hi)
        b = np.clip(ranges[:, 1], box_lo, box_hi)
        seeds[k] = a + (0.02 + 0.96 * unit) * (b - a)
    extra = np.zeros((N, 0, n)) if starts is None else np.asarray(starts, dtype=float)
    per = SEEDS + extra.shape[1] + 1
    q0 = np.concatenate([seeds, extra, np.broadcast_to(home(robot), (N, 1, n))],
                        axis=1).reshape(-1, n)
    sphere = T_flange[:, :3, :3] @ np.asarray(robot.tool_xyz) + T_flange[:, :3, 3]
    sol = solve_ik(model_for(robot), base_frame_parameters(robot), np.repeat(sphere, per, 0),
                   q0, lo, hi, target_rot=np.repeat(T_flange[:, :3, :3], per, 0),
                   revolute=robot.revolute_mask, max_iter=MAX_ITER)
    good = (sol.converged & sol.within_limits).reshape(N, per)
    q = _wrap(sol.q, robot.revolute_mask).reshape(N, per, n)
    out = []
    for k in range(N):
        found: list[np.ndarray] = []
        for cand in q[k][good[k]]:
            if not any(np.all(np.abs(_wrap(cand - f, robot.revolute_mask)) < SAME_SOLUTION)
                       for f in found):
                found.append(cand)
        out.append(np.array(found).reshape(-1, n))
    return out


def halton(count: int, dim: int) -> np.ndarray:
    """The first ``count`` points of the Halton sequence in [0, 1)^dim (deterministic)."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37][:dim]
    out = np.zeros((count, dim))
    for j, base in enumerate(primes):
        for i in range(count):
            f, k, x = 1.0, i + 1, 0.0
            while k > 0:
                f /= base
                x += f * (k % base)
                k //= base
            out[i, j] = x
    return out


def _wrap(q: np.ndarray, revolute: np.ndarray) -> np.ndarray:
    """Revolute joints into (-pi, pi]."""
    q = np.array(q, dtype=float)
    q[..., revolute] = -((-q[..., revolute] + np.pi) % (2 * np.pi) - np.pi)
    return q


def choose(robot: Robot, solutions: np.ndarray, rule: Rule, previous: np.ndarray
           ) -> np.ndarray | None:
    """The solution the controller picks: each joint shifted by full turns to the value
    nearest to ``previous`` that the rule admits (within the limits), then among the
    solutions whose arm bits the rule admits, the nearest. None when there is none."""
    if len(solutions) == 0:
        return None
    lo, hi = robot.joint_limits()
    revolute = robot.revolute_mask
    behind, forward = arm_bits(robot, solutions)
    best, best_cost = None, math.inf
    for s, b, f in zip(solutions, behind, forward, strict=True):
        if not rule.arm_ok(bool(b), bool(f)):
            continue
        q = np.empty_like(s)
        for j, value in enumerate(s):
            values = _turns(value, lo[j], hi[j]) if revolute[j] else [value]
            values = [v for v in values if lo[j] - 1e-12 <= v <= hi[j] + 1e-12
                      and rule.joint_ok(j, math.degrees(v))]
            if not values:
                break
            q[j] = min(values, key=lambda v, j=j: abs(v - previous[j]))
        else:
            cost = float(np.sum((q - previous) ** 2))
            if cost < best_cost:
                best, best_cost = q, cost
    return best


def _turns(value: float, lo: float, hi: float) -> list[float]:
    """``value + 2 pi k`` for every k that lands within [lo, hi] (and value itself)."""
    two_pi = 2 * math.pi
    k_lo = math.ceil((lo - value) / two_pi - 1e-12) if math.isfinite(lo) else -1
    k_hi = math.floor((hi - value) / two_pi + 1e-12) if math.isfinite(hi) else 1
    return [value + k * two_pi for k in range(k_lo, k_hi + 1)] or [value]
