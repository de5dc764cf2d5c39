"""Shared checks of the robot-program tests: a program compensated as the docs say."""

from __future__ import annotations

import atexit
import functools
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np

from optcal.compensate import base_frame_parameters, compensate
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.programs import dialect_for, read_program
from optcal.programs.common import TargetKind
from optcal.programs.compensation import tcp_frame
from optcal.programs.configuration import abb_confdata, kuka_status_turn
from optcal.simulate import perturb_robot
from tests.conftest import TEST_DATA, robot_path

PROGRAMS = TEST_DATA / "programs"
# the sample programs and the robot each is written for
SAMPLES = {"pick_place.script": "ur5", "palletize.src": "industrial6r",
           "palletize.dat": "industrial6r", "MainModule.mod": "industrial6r",
           "WELD.prg": "industrial6r"}


def robots(name: str, seed: int = 7):
    """(nominal, calibrated): the bundled robot and a perturbed copy (industrial preset)."""
    nominal = load_robot(robot_path(name))
    return nominal, perturb_robot(nominal, np.random.default_rng(seed))


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle between two orientations, deg (accurate near zero, unlike acos)."""
    from scipy.spatial.transform import Rotation

    return math.degrees(Rotation.from_matrix(Ra.T @ Rb).magnitude())


def configuration_fields(dialect, target) -> dict[str, int]:
    names = {"krl": ("S", "T"), "rapid": ("cf1", "cf4", "cf6", "cfx")}.get(
        dialect.language.value, ())
    return {n: int(target.value(n)) for n in names if n in target.fields}


def expected_fields(dialect, robot, q: np.ndarray, old: dict[str, int]) -> dict[str, int]:
    """The configuration fields a controller needs for joints q (an independent route:
    the bit functions, not the chooser)."""
    match dialect.language.value:
        case "krl":
            s, t = (int(v[0]) for v in kuka_status_turn(robot, q[None]))
            out = {}
            if "S" in old:
                out["S"] = (old["S"] & ~0b111) | s
            if "T" in old:
                out["T"] = (old["T"] & ~0b111111) | t
            return out
        case "rapid":
            return dict(zip(("cf1", "cf4", "cf6", "cfx"),
                            (int(v) for v in abb_confdata(robot, q[None])[0]), strict=True))
        case _:
            return {}


def outside_numbers(program) -> list[str]:
    """The program text between the numbers of its targets."""
    spans = sorted((n.start, n.end) for t in program.targets for n in t.fields.values()
                   if n.text)
    pieces, pos = [], 0
    for a, b in spans:
        pieces.append(program.text[pos:a])
        pos = b
    pieces.append(program.text[pos:])
    return pieces


def check_compensated(original: Path, compensated: Path, nominal, calibrated,
                      tcp=None) -> dict[str, float]:
    """Assert that ``compensated`` is ``original`` compensated as documented; returns the
    largest deviations found (deg, mm)."""
    old, new = read_program(original), read_program(compensated)
    assert old.language is new.language and old.encoding == new.encoding
    assert len(old.targets) == len(new.targets)
    # everything but the targets' numbers is byte-identical
    assert outside_numbers(old) == outside_numbers(new)
    assert old.data.count(b"\r\n") == new.data.count(b"\r\n")
    dialect = dialect_for(old.language)
    model, p_nom = model_for(nominal), base_frame_parameters(nominal)
    T_ft = tcp_frame(nominal, tcp)
    # the Cartesian targets' joints: recover them from the compensated program's own
    # record (compensate_program) and check them independently against the original poses
    from optcal.programs.compensation import compensate_program

    result = compensate_program(calibrated, nominal, old, tcp=tcp)
    assert not result.failures, result.failures
    worst = {"joint_deg": 0.0, "pose_mm": 0.0, "pose_deg": 0.0, "ik_mm": 0.0}
    for k, t in enumerate(old.targets):
        if t.kind is TargetKind.CARTESIAN:
            T_ik = model.pose(result.q_before[k][None], p_nom)[0] @ T_ft
            T_written = dialect.pose(t)
            worst["ik_mm"] = max(worst["ik_mm"], float(np.linalg.norm(T_ik[:3, 3]
                                                                      - T_written[:3, 3])))
            assert rotation_angle_deg(T_ik[:3, :3], T_written[:3, :3]) < 1e-6
            fields = configuration_fields(dialect, t)
            if fields and t.motion.upper() not in ("LIN", "CIRC", "SLIN", "SCIRC"):
                # the configuration the program asked for (within the rounding tolerance)
                got = expected_fields(dialect, nominal, result.q_before[k], fields)
                for name, value in fields.items():
                    if got[name] != value:
                        assert _near_boundary(result.q_before[k], name), (t.label, name)
    # the joints: exactly what compensate() gives for the same joint values, in one call
    direct = compensate(calibrated, nominal, result.q_before)
    assert direct.ok.all()
    for k, (t_old, t_new) in enumerate(zip(old.targets, new.targets, strict=True)):
        assert t_new.kind is t_old.kind and t_new.line == t_old.line
        q_cmd = direct.q[k]
        if t_new.kind is TargetKind.JOINT:
            worst["joint_deg"] = max(worst["joint_deg"],
                                     float(np.degrees(np.abs(dialect.joints(t_new) - q_cmd))
                                           .max()))
        else:
            T_cmd = model.pose(q_cmd[None], p_nom)[0] @ T_ft
            T_new = dialect.pose(t_new)
            worst["pose_mm"] = max(worst["pose_mm"],
                                   float(np.linalg.norm(T_new[:3, 3] - T_cmd[:3, 3])))
            worst["pose_deg"] = max(worst["pose_deg"],
                                    rotation_angle_deg(T_new[:3, :3], T_cmd[:3, :3]))
            fields = configuration_fields(dialect, t_new)
            assert fields == expected_fields(dialect, nominal, q_cmd, fields)
    # and the compensation did move them (so that this check can fail)
    moved = [float(np.degrees(np.abs(direct.q[k] - result.q_before[k])).max())
             for k in range(len(old.targets))]
    assert min(moved) > 1e-3
    assert worst["joint_deg"] < 1e-9 and worst["pose_mm"] < 1e-9 and worst["pose_deg"] < 1e-9
    assert worst["ik_mm"] < 1e-6
    return worst


def _near_boundary(q: np.ndarray, name: str) -> bool:
    """A joint within the configuration tolerance of a sign or quadrant boundary."""
    deg = np.degrees(q)
    rel = np.minimum(np.abs(deg), np.abs(np.abs(deg) - 180.0))
    quad = np.abs(deg / 90.0 - np.round(deg / 90.0)) * 90.0
    return bool(np.any(rel < 0.02) or np.any(quad < 0.02))


@functools.cache
def small_plan(name: str) -> Path:
    """A plan made once per test session by ``optcal plan`` (30 candidates per hole, one
    random plan for the comparison) for a bundled robot on the bundled plate."""
    from tests.conftest import PLATE_PATH, run_cli

    folder = Path(tempfile.mkdtemp(prefix="optcal_plans_"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    path = folder / f"plan_{name}.csv"
    done = run_cli("plan", robot_path(name), PLATE_PATH, "--out", path, "--candidates", "30",
                   "--random-plans", "1", "--seed", "3")
    assert done.returncode == 0, done.stderr
    return path
