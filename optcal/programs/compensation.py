"""Compensation of a robot program: every target moved for the calibrated robot.

Every joint target is compensated exactly as ``optcal.compensate.compensate`` compensates
the same joint values (all targets of the program in one call, in text order). A Cartesian
target is first turned into joints as the controller would, on the NOMINAL model (its TCP
pose, the TCP frame ``T_flange_tcp``, and the configuration rule of
``optcal.programs.configuration``), those joints are compensated, and the target is written
back as the TCP pose that the nominal model gives at the compensated joints (with the
configuration fields of those joints): the controller, which knows only the nominal model,
then goes to the compensated joints. Only the targets' numbers change; the rest of the file
stays byte-identical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optcal.compensate import Compensation, CompensationSettings, base_frame_parameters, compensate
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot
from optcal.model.transforms import homogeneous
from optcal.programs import dialect_for, poses
from optcal.programs.common import Number, Program, TargetKind
from optcal.programs.configuration import Nearest, choose, home, solution_sets


@dataclass(frozen=True)
class ProgramCompensation:
    """The compensated program and what moved.

    data : the new program's bytes (targets that failed are unchanged).
    q_before, q_after : (N, n) joints of every target before and after (rad; NaN where a
        target could not be read or solved).
    joint_change_deg : (N,) largest joint change per target (NaN when failed).
    position_change_mm : (N,) TCP displacement of the commanded pose on the nominal model.
    failures : (target index, reason) of the targets that could not be compensated.
    """

    program: Program
    data: bytes
    q_before: np.ndarray
    q_after: np.ndarray
    joint_change_deg: np.ndarray
    position_change_mm: np.ndarray
    failures: tuple[tuple[int, str], ...]
    compensation: Compensation | None

    def counts(self) -> dict[TargetKind, tuple[int, int]]:
        """(moved, total) targets per kind."""
        failed = {k for k, _ in self.failures}
        out = {}
        for kind in TargetKind:
            idx = [k for k, t in enumerate(self.program.targets) if t.kind is kind]
            out[kind] = (sum(k not in failed for k in idx), len(idx))
        return out

    def summary(self) -> list[str]:
        """Lines for the terminal: what moved, by how much, what could not be moved."""
        counts = self.counts()
        ok = np.isfinite(self.joint_change_deg)
        lines = []
        for kind, word in ((TargetKind.JOINT, "joint"), (TargetKind.CARTESIAN, "Cartesian")):
            moved, total = counts[kind]
            sel = ok & np.array([t.kind is kind for t in self.program.targets], dtype=bool)
            if total == 0:
                lines.append(f"{word} targets: none")
                continue
            lines.append(f"{word} targets: {moved} of {total} compensated, max joint change "
                         f"{self.joint_change_deg[sel].max(initial=0.0):.4g} deg, max TCP "
                         f"position change {self.position_change_mm[sel].max(initial=0.0):.4g}"
                         f" mm")
        for k, why in self.failures:
            t = self.program.targets[k]
            lines.append(f"not compensated, kept unchanged: line {t.line} ({t.label}): {why}")
        return lines


def tcp_frame(robot: Robot, tcp: tuple[float, ...] | None = None) -> np.ndarray:
    """``T_flange_tcp``: by default at ``tool.xyz`` (the probe sphere's centre) with the
    flange's orientation; ``tcp`` = (x, y, z mm, r, p, y deg) gives another, with the robot
    file's rotation convention ``Rz(y) Ry(p) Rx(r)``."""
    if tcp is None:
        return homogeneous(np.eye(3), np.asarray(robot.tool_xyz, dtype=float))
    return poses.frame_matrix(tcp[:3], tcp[3:])


def compensate_program(calibrated: Robot, nominal: Robot, program: Program,
                       tcp: tuple[float, ...] | None = None,
                       settings: CompensationSettings | None = None,
                       progress=None, work_object: tuple[float, ...] | None = None
                       ) -> ProgramCompensation:
    """Compensate every target of ``program`` (see the module docstring).

    Targets that cannot be compensated (not literal, partial, no joint solution that the
    controller would take, outside the calibrated robot's limits) are listed in
    ``failures`` and left unchanged; the caller decides whether that is an error.
    ``tcp`` is (x, y, z mm, r, p, y deg) of the TCP in the flange frame (``tcp_frame``);
    ``work_object`` the same of the frame the Cartesian targets are written in, in the
    robot's base frame (default: the base frame itself);
    ``progress(done, total)`` is called after the inverse kinematics and after each
    compensation step. Raises ModelError when the language cannot drive the robots.
    """
    dialect = dialect_for(program.language)
    dialect.check_robot(nominal)
    dialect.check_robot(calibrated)
    targets = program.targets
    N, n = len(targets), nominal.n_joints
    T_flange_tcp = tcp_frame(nominal, tcp)
    tcp_flange = np.linalg.inv(T_flange_tcp)
    T_base_wobj = np.eye(4) if work_object is None else \
        poses.frame_matrix(work_object[:3], work_object[3:])
    q_before, T_before, failures = controller_joints(nominal, program, T_base_wobj, tcp_flange)
    s = settings or CompensationSettings()
    if progress is not None:
        progress(1, 1 + s.max_iter)
    good = [k for k in range(N) if k not in failures]
    q_after = np.full((N, n), np.nan)
    result = None
    if good:
        step = None if progress is None else (lambda done, total: progress(1 + done, 1 + total))
        result = compensate(calibrated, nominal, q_before[good], s, progress=step)
        for row, k in enumerate(good):
            if result.ok[row]:
                q_after[k] = result.q[row]
            else:
                failures[k] = ("outside the calibrated robot's joint limits"
                               if not result.within_limits[row] else
                               "the calibrated robot cannot reach the point within its joint "
                               f"limits (closest {result.position_error_mm[row]:.3g} mm away)")
    done = [k for k in good if k not in failures]
    model, p_nom = model_for(nominal), base_frame_parameters(nominal)
    T_after = np.full((N, 4, 4), np.nan)
    if done:
        T_after[done] = model.pose(q_after[done], p_nom) @ T_flange_tcp
        T_old = model.pose(q_before[done], p_nom) @ T_flange_tcp
        for row, k in enumerate(done):
            if targets[k].kind is TargetKind.JOINT:
                T_before[k] = T_old[row]
    replacements: dict[Number, str] = {}
    for k in done:
        t = targets[k]
        if t.kind is TargetKind.JOINT:
            replacements |= dialect.joint_texts(t, q_after[k])
        else:
            replacements |= dialect.pose_texts(t, np.linalg.solve(T_base_wobj, T_after[k]),
                                               q_after[k], nominal)
    change = np.degrees(np.abs(q_after - q_before)).max(axis=1)
    moved = np.linalg.norm(T_after[:, :3, 3] - T_before[:, :3, 3], axis=1)
    return ProgramCompensation(program, program.rewrite(replacements), q_before, q_after,
                               change, moved, tuple(sorted(failures.items())), result)


def controller_joints(nominal: Robot, program: Program, T_base_wobj: np.ndarray,
                      tcp_flange: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, dict[int, str]]:
    """The joints (N, n, rad) of every target as the controller takes them on the nominal
    robot, the Cartesian targets' TCP poses in the base frame (N, 4, 4; NaN for joint
    targets), and the targets that have none (index: reason)."""
    dialect = dialect_for(program.language)
    targets = program.targets
    N, n = len(targets), nominal.n_joints
    failures: dict[int, str] = {k: t.problem for k, t in enumerate(targets) if t.problem}
    q_before = np.full((N, n), np.nan)
    T_before = np.full((N, 4, 4), np.nan)
    for k, t in enumerate(targets):
        if k in failures:
            continue
        if t.kind is TargetKind.JOINT:
            q_before[k] = dialect.joints(t)
        else:
            T_before[k] = T_base_wobj @ dialect.pose(t)
    cart = [k for k, t in enumerate(targets) if t.kind is TargetKind.CARTESIAN
            and k not in failures]
    rules = {k: dialect.rule(targets[k]) for k in cart}
    previous_joint = _previous_joint_targets(q_before, cart, home(nominal))
    sets = solution_sets(nominal, T_before[cart] @ tcp_flange, [rules[k] for k in cart],
                         starts=previous_joint[:, None, :] if cart else None)
    solved = dict(zip(cart, sets, strict=True))
    previous = home(nominal)
    for k in range(N):  # in text order: the previous target decides the nearest solution
        if k in solved:
            q = choose(nominal, solved[k], rules[k], previous)
            if q is None:
                wanted = "" if isinstance(rules[k], Nearest) else f" with {rules[k]}"
                failures[k] = (f"no joint solution within the joint limits{wanted} on the "
                               "nominal robot")
                continue
            q_before[k] = q
        if np.all(np.isfinite(q_before[k])):
            previous = q_before[k]
    return q_before, T_before, failures


def _previous_joint_targets(q_before: np.ndarray, rows: list[int], fallback: np.ndarray
                            ) -> np.ndarray:
    """For each row, the nearest joint target before it in the text (or ``fallback``)."""
    out = []
    last = fallback
    wanted = set(rows)
    for k in range(len(q_before)):
        if k in wanted:
            out.append(last)
        if np.all(np.isfinite(q_before[k])):
            last = q_before[k]
    return np.array(out).reshape(len(rows), len(fallback))
