"""A point plan as a robot program: a joint move to each planned configuration and a stop.

A point plan (``optcal plan --points N --setups K``: rows of placement, touch and the
joints, no hole) lists the configurations where an instrument (a laser tracker, a camera)
measures the target on the flange. The program visits them in the plan's order: before the
first point of each set-up, a stop for the operator to set up the instrument; then for
each point a joint move to its configuration (the touch programs' approach speed, to a
standstill) and a stop for the operator or the instrument to measure ("Measure point k of
set-up S"). Nothing touches anything, so there is no approach along the stylus: the move to
the next point starts from the last one. Comments name the set-up, the point and the plan
line. The joint targets are the only numeric lists of n values in the program, written as
the touch programs write them (``optcal.programs.touches``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from optcal.files.measurements import Measurements
from optcal.model.robot import Robot
from optcal.programs import dialect_for
from optcal.programs.common import Language, PlannedPoint, program_name
from optcal.programs.touches import NAME_LIMITS, touch_numbers


def is_point_plan(plan: Measurements) -> bool:
    """Whether a plan lists instrument points (no ``hole`` or ``plane`` column)."""
    columns = set(plan.table.columns)
    return "hole" not in columns and "plane" not in columns


def planned_points(plan: Measurements) -> list[PlannedPoint]:
    """Every planned point in the plan's order (joints rad); the point number is the
    plan's ``touch``, else the count within its set-up."""
    numbers = touch_numbers(plan)
    q = np.asarray(plan.q, dtype=float)
    out, seen = [], set()
    for k in range(len(plan)):
        setup = str(plan.placement[k])
        out.append(PlannedPoint(setup, numbers[k], int(plan.lines[k]), q[k],
                                first_of_setup=setup not in seen))
        seen.add(setup)
    return out


def point_program(robot: Robot, plan: Measurements, language: Language, out_path: str) -> str:
    """The program text that visits every planned point (see the module docstring).

    Raises ModelError when the language cannot drive the robot."""
    dialect = dialect_for(language)
    dialect.check_robot(robot)
    points = planned_points(plan)
    name = program_name(Path(out_path).stem, NAME_LIMITS[language], fallback="optcal_points")
    unit = "rad" if language is Language.URSCRIPT else "deg"
    setups = len({p.setup for p in points})
    header = [f"optcal point program: {len(points)} planned points in {setups} set-ups of "
              f"{Path(plan.file).name}, robot {robot.name}",
              "Before each set-up: stop to set up the instrument. For each point: joint move "
              "to its configuration,",
              f"stop to measure the target on the flange. Joint targets in {unit}."]
    return dialect.point_program(points, name, header)
