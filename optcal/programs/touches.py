"""The plan as a robot program: approach, touch, stop, back, for every planned touch.

For each planned touch, in the plan's order: a joint move to the approach configuration (the
sphere centre ``approach`` mm back along the stylus, ``p_sphere - approach * stylus``, with
the touch's flange orientation, solved on the nominal robot from the touch's joints within
the joint limits), a slow joint move to the planned touch configuration, a stop for the
operator to seat the probe and record the joints, and the slow joint move back to the
approach (so that the probe leaves the hole along the stylus). A face touch (a plan row
with a ``plane`` id and the face's world normal in ``normal_x, normal_y, normal_z``, as
``optcal plan`` writes them) approaches along the face's normal instead, ``p_sphere +
approach * normal``, and its stop asks to rest the probe on the face. Comments name the placement,
the hole, the touch and the plan line. The joint targets are the only numeric lists of n
values in the program: URScript ``movej([j1, ..., j6], ...)`` in rad, KRL
``PTP {A1 .., ..., A6 ..}`` in deg, RAPID ``MoveAbsJ [[j1, ..., j6], [9E9, ...]], ...`` in
deg, each number the shortest text that reads back as the same double.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optcal.exceptions import PlanningError
from optcal.files.measurements import Measurements
from optcal.model.ik import solve_ik
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot
from optcal.programs import dialect_for
from optcal.programs.common import Language, PlannedTouch, program_name

# A move from the approach to the touch that turns a joint by more than this is another arm
# branch (a singularity between them), not a straight approach along the stylus.
MAX_APPROACH_SWING_DEG = 45.0
NAME_LIMITS = {Language.URSCRIPT: 64, Language.KRL: 24, Language.RAPID: 32}


def touch_numbers(plan: Measurements, plane: np.ndarray | None = None) -> list[str]:
    """Each row's touch number as text (the plan's, else the count within its hole, or
    its face: ``plane`` (N,) the face ids, "" on hole rows)."""
    counts: dict[tuple[str, str], int] = {}
    out = []
    for k in range(len(plan)):
        key = (str(plan.placement[k]), f"face {plane[k]}" if plane is not None and plane[k]
               else str(plan.hole[k]))
        counts[key] = counts.get(key, 0) + 1
        t = plan.touch[k]
        out.append(str(int(t)) if np.isfinite(t) and float(t).is_integer()
                   else (repr(float(t)) if np.isfinite(t) else str(counts[key])))
    return out


@dataclass(frozen=True)
class Approaches:
    """Approach configurations of touch configurations (see ``approach_configurations``).

    q : (N, n) joints (rad), each revolute joint on the same turn as the touch's.
    reachable : (N,) solved within the limits, on the touch's arm branch.
    position_error_mm : (N,) distance of the solved sphere centre from the approach point.
    swing_deg : (N,) largest joint change between the approach and the touch.
    """

    q: np.ndarray
    reachable: np.ndarray
    position_error_mm: np.ndarray
    swing_deg: np.ndarray


def approach_configurations(robot: Robot, q_touch: np.ndarray, approach_mm: float,
                            normals: np.ndarray | None = None) -> Approaches:
    """The joints that put the sphere centre ``approach_mm`` back along the stylus (or, on
    rows of ``normals`` (N, 3) that are finite, ``approach_mm`` off the face along that
    unit world normal) with the touch's flange orientation, solved on ``robot`` from the
    touch joints (rad, (N, n)), within the joint limits. A planner can call this to avoid
    touches whose approach is not reachable."""
    q_touch = np.atleast_2d(np.asarray(q_touch, dtype=float))
    model, p = model_for(robot), robot.parameters()
    T = model.pose(q_touch, p)
    sphere = model.position(q_touch, p)
    back = -(T[:, :3, :3] @ robot.tool_axis_unit())
    if normals is not None:
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        face = np.all(np.isfinite(normals), axis=1)
        back[face] = normals[face] / np.linalg.norm(normals[face], axis=1, keepdims=True)
    lo, hi = robot.joint_limits()
    sol = solve_ik(model, p, sphere + approach_mm * back, q_touch, lo, hi,
                   target_rot=T[:, :3, :3], revolute=robot.revolute_mask)
    q_app = sol.q.copy()
    rev = robot.revolute_mask
    # the same turn of each revolute joint as the touch (the solver wraps into the limits)
    nearest = q_touch + (q_app - q_touch + np.pi) % (2 * np.pi) - np.pi
    inside = np.all((nearest >= lo) & (nearest <= hi), axis=1)
    q_app[:, rev] = np.where(inside[:, None], nearest, q_app)[:, rev]
    swing = np.degrees(np.abs(q_app - q_touch)[:, rev].max(axis=1, initial=0.0))
    reachable = sol.converged & sol.within_limits & (swing <= MAX_APPROACH_SWING_DEG)
    return Approaches(q_app, reachable, sol.position_error, swing)


def face_normals(plan: Measurements, plane: np.ndarray) -> np.ndarray:
    """The world normals (N, 3) of the face rows (``normal_x, normal_y, normal_z``), NaN on
    hole rows. PlanningError naming the line of a face row without a finite normal."""
    out = np.full((len(plan), 3), np.nan)
    rows = np.flatnonzero(plane != "")
    if not rows.size:
        return out
    table = plan.table
    columns = ("normal_x", "normal_y", "normal_z")
    for k in rows:
        try:
            n = np.array([float(table[c].iloc[k]) for c in columns])
        except (KeyError, ValueError, TypeError):
            n = np.full(3, np.nan)
        if not (np.all(np.isfinite(n)) and np.linalg.norm(n) > 1e-9):
            raise PlanningError(None, f"{plan.file}: line {plan.lines[k]}: the face touch of "
                                f"'{plane[k]}' needs the face's normal in normal_x, normal_y, "
                                "normal_z (optcal plan writes them)")
        out[k] = n / np.linalg.norm(n)
    return out


def planned_touches(robot: Robot, plan: Measurements, approach_mm: float
                    ) -> list[PlannedTouch]:
    """Approach and touch joints of every planned touch (rad); face touches approach along
    their face's normal.

    Raises PlanningError naming the placement, hole (or face) and touch whose approach
    cannot be reached within the joint limits."""
    q_touch = np.asarray(plan.q, dtype=float)
    plane = plan.plane
    app = approach_configurations(robot, q_touch, approach_mm, face_normals(plan, plane))
    numbers = touch_numbers(plan, plane)
    bad = np.flatnonzero(~app.reachable)
    if bad.size:
        k = int(bad[0])
        along = "off the face along its normal" if plane[k] else "back along the stylus"
        why = (f"the approach {approach_mm:g} mm {along} is on another arm "
               f"branch (a joint turns {app.swing_deg[k]:.0f} deg between it and the touch)"
               if app.position_error_mm[k] < 1e-6 else
               f"the approach {approach_mm:g} mm {along} is not reachable "
               f"within the joint limits (closest {app.position_error_mm[k]:.3g} mm away)")
        more = f"; {bad.size} planned touches have this problem" if bad.size > 1 else ""
        where = f"face {plane[k]}, " if plane[k] else ""
        raise PlanningError(None if plane[k] else plan.hole[k],
                            f"placement {plan.placement[k]}, {where}touch "
                            f"{numbers[k]} (plan line {plan.lines[k]}): {why}{more}; plan "
                            "again, or use a shorter --approach")
    return [PlannedTouch(str(plan.placement[k]), "" if plane[k] else str(plan.hole[k]),
                         numbers[k], int(plan.lines[k]), app.q[k], q_touch[k],
                         str(plane[k])) for k in range(len(plan))]


def touch_program(robot: Robot, plan: Measurements, language: Language, out_path: str,
                  approach_mm: float = 20.0) -> str:
    """The program text that visits every planned touch (see the module docstring).

    Raises ModelError when the language cannot drive the robot, PlanningError when an
    approach is not reachable."""
    dialect = dialect_for(language)
    dialect.check_robot(robot)
    if not (math.isfinite(approach_mm) and approach_mm >= 0):
        raise PlanningError(None, f"the approach distance must be a number >= 0 mm, got "
                            f"{approach_mm}")
    touches = planned_touches(robot, plan, approach_mm)
    name = program_name(Path(out_path).stem, NAME_LIMITS[language])
    unit = "rad" if language is Language.URSCRIPT else "deg"
    header = [f"optcal touch program: {len(touches)} planned touches of "
              f"{Path(plan.file).name}, robot {robot.name}",
              f"For each touch: joint move to the approach ({approach_mm:g} mm back along the "
              "stylus; on a face: off the face along its normal),",
              "slow joint move to the touch, stop to seat the probe (on a face: rest it) and "
              "record the joints,",
              f"slow joint move back to the approach. Joint targets in {unit}."]
    return dialect.touch_program(touches, name, header)
