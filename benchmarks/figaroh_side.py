"""FIGAROH side by side with optcal on simulated laser-tracker data of a UR10.

    pip install -e '.[figaroh]'            # FIGAROH and example-robot-data (benchmark only)
    python benchmarks/figaroh_side.py [--seeds 0,1,2] [--setups 2] [--poses 40]

The robot is the UR10 of example-robot-data (``ur10_joint_limited_robot.urdf``) with a
reflector link ``probe`` added ``PROBE_OFFSET_M`` from ``tool0`` (a tracker SMR on a bracket);
optcal's robot file is made from that URDF by ``optcal import-urdf --base base_link --tip
probe``, FIGAROH loads the same URDF, so both start from the same nominal geometry.

Tracker data (``simulate_tracker_data``): a true robot (``optcal.simulate.perturb_robot``),
per instrument set-up a random tracker pose a few metres from the robot and random
configurations within the joint limits whose probe point is above the robot's base plane;
the probe point in the tracker's frame with Gaussian noise per axis.

FIGAROH (``calibrate_with_figaroh``) is driven as its documentation and its UR10 example
show: a unified YAML configuration (``full_params``, position-only marker, the default
``structural`` estimation), a CSV of ``x1, y1, z1`` (m) and joint values (rad), a
``BaseCalibration`` subclass whose cost function is the one of the class docstring,
``known_baseframe = known_tipframe = False`` (the tracker pose and the reflector offset are
unknowns), ``initialize()`` and ``solve()``. FIGAROH 1.0 has ONE unknown base frame: it
cannot take several tracker set-ups in one fit. ``SetupHandling`` says what it is given
instead (the first set-up only, or all set-ups registered into the first one's frame with
the TRUE tracker poses, which gives FIGAROH information a real user does not have).

FIGAROH's parameter selection is its ``estimation.method`` (``figaroh_estimation``); the
table shows its default ``structural`` and the guide's alternatives. On 40 points of one
set-up ``structural`` keeps 26 parameters, one identifiable direction short (its base-frame
renaming replaces ``d_py_shoulder_lift_joint`` and the data check drops
``d_phix_shoulder_lift_joint``, which could stand for it): its fit then stays at about 1 mm.
``excitation`` and ``map`` keep the complete 27 (map: all 45 with priors). Its model family
contains the truth (6 placement errors per joint, free tracker pose and reflector point): on
noise-free data it recovers the truth to 1e-12 mm.

The evaluation: RMS and max probe-position error over random configurations within the
limits after the best rigid alignment onto the truth (``optcal.alignment.aligned_errors``).
The script prints, per seed, the nominal's and FIGAROH's figures and FIGAROH's wall and CPU
time, and optcal's (``optcal_fit``, the whole ``identify()``); the target (optcal's RMS over
the seeds at most FIGAROH's most accurate method's, its median time at least 10x shorter) is
judged and the exit status is 1 when it is missed or cannot be judged (FIGAROH missing).
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import argparse
import contextlib
import enum
import io
import logging
import math
import os
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import yaml

from benchmarks.harness import Targets
from optcal.alignment import aligned_errors
from optcal.exceptions import ModelError
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import Robot, load_robot
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations

MM_PER_M = 1000.0
UR10_URDF = "ur_description/urdf/ur10_joint_limited_robot.urdf"
PROBE_LINK = "probe"
PROBE_OFFSET_M = (0.04, -0.025, 0.11)  # reflector centre in tool0, m
TRACKER_DISTANCE_MM = (2500.0, 4000.0)  # horizontal distance of a set-up from the base
TRACKER_HEIGHT_MM = (0.0, 1500.0)
MIN_PROBE_HEIGHT_MM = 0.0  # probe points below the base plane are not measured


# --------------------------------------------------------------------- the robot
def missing_extra(package: str) -> ModelError:
    return ModelError(f"{package} is not installed: pip install -e '.[figaroh]' "
                      "(the benchmark's optional extra)")


def ur10_urdf_source() -> Path:
    """The UR10 URDF shipped by the ``example-robot-data`` distribution (cmeel layout)."""
    import importlib.metadata as metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise missing_extra("example-robot-data") from None
    for f in dist.files or ():
        if str(f).endswith(UR10_URDF):
            return Path(str(dist.locate_file(f)))
    raise ModelError(f"example-robot-data has no {UR10_URDF}")


def write_probe_urdf(folder: str | Path, offset_m: tuple[float, float, float] = PROBE_OFFSET_M
                     ) -> Path:
    """A copy of the UR10 URDF with a link ``probe`` fixed ``offset_m`` (m) from ``tool0``.

    Visual and collision geometry are left out (kinematics only, no mesh files to find).
    """
    tree = ET.parse(ur10_urdf_source())
    root = tree.getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    ET.SubElement(root, "link", name=PROBE_LINK)
    joint = ET.SubElement(root, "joint", name="tool0-probe_fixed_joint", type="fixed")
    ET.SubElement(joint, "origin", xyz=" ".join(repr(v) for v in offset_m), rpy="0 0 0")
    ET.SubElement(joint, "parent", link="tool0")
    ET.SubElement(joint, "child", link=PROBE_LINK)
    path = Path(folder) / "ur10_probe.urdf"
    tree.write(path, encoding="utf-8", xml_declaration=True)
    return path


def import_ur10(folder: str | Path) -> tuple[Robot, Path]:
    """The probe URDF written into ``folder`` and optcal's robot file made from it by
    ``optcal import-urdf`` (``folder/ur10.yaml``); returns the loaded robot and the URDF."""
    from optcal.cli import main as optcal_main

    urdf = write_probe_urdf(folder)
    out = Path(folder) / "ur10.yaml"
    with contextlib.redirect_stdout(io.StringIO()):
        code = optcal_main(["import-urdf", str(urdf), "--base", "base_link", "--tip",
                            PROBE_LINK, "--out", str(out)])
    if code != 0:
        raise ModelError(f"optcal import-urdf {urdf} failed (exit {code})")
    return load_robot(out), urdf


def fk_difference(robot: Robot, urdf: str | Path, rng: np.random.Generator,
                  count: int = 300) -> float:
    """Largest distance (mm) between optcal's probe point and Pinocchio's ``probe`` link
    origin on the URDF, over ``count`` random configurations within the limits."""
    from optcal.files.urdf import load_urdf_chain

    chain = load_urdf_chain(urdf, "base_link", PROBE_LINK)
    q = random_configurations(robot, count, rng)
    return float(np.max(np.linalg.norm(sphere_positions(robot, q) - chain.positions(q),
                                       axis=1)))


# --------------------------------------------------------------------- tracker data
@dataclass(frozen=True)
class TrackerData:
    """Simulated tracker measurements.

    ``q`` (N, n) joint values, internal units (rad, mm); ``setup`` (N,) set-up labels;
    ``points_mm`` (N, 3) measured probe points in the set-up's instrument frame, mm;
    ``truth`` the true robot; ``T_world_instrument`` per label, (4, 4) with mm.
    """

    q: np.ndarray
    setup: np.ndarray
    points_mm: np.ndarray
    truth: Robot
    T_world_instrument: dict[str, np.ndarray]
    noise_mm: float


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation matrix uniform on SO(3) (from a normalised Gaussian quaternion)."""
    quaternion = rng.normal(size=4)
    w, x, y, z = quaternion / np.linalg.norm(quaternion)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def random_instrument_pose(rng: np.random.Generator) -> np.ndarray:
    """T_world_instrument (4, 4), mm: a random rotation, a random azimuth around the robot
    at ``TRACKER_DISTANCE_MM`` and a height within ``TRACKER_HEIGHT_MM``."""
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    distance = rng.uniform(*TRACKER_DISTANCE_MM)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = (distance * math.cos(azimuth), distance * math.sin(azimuth),
                rng.uniform(*TRACKER_HEIGHT_MM))
    return T


def visible_configurations(truth: Robot, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` random configurations within the limits whose true probe point is above the
    base plane (z > ``MIN_PROBE_HEIGHT_MM``), internal units."""
    kept: list[np.ndarray] = []
    total = 0
    for _ in range(100):
        q = random_configurations(truth, 2 * count, rng)
        q = q[sphere_positions(truth, q)[:, 2] > MIN_PROBE_HEIGHT_MM]
        kept.append(q)
        total += len(q)
        if total >= count:
            return np.concatenate(kept)[:count]
    raise ModelError(f"fewer than {count} configurations of {truth.name} above the base plane")


def simulate_tracker_data(robot: Robot, rng: np.random.Generator, setups: int = 2,
                          poses: int = 40, noise_mm: float = 0.02,
                          preset: str = "industrial") -> TrackerData:
    """A true robot measured by a tracker from ``setups`` set-ups, ``poses`` each.

    The true robot is ``robot`` with ``perturb_robot`` errors of ``preset`` (its base stays
    the world frame); each set-up has a random tracker pose (``random_instrument_pose``);
    its measured points are ``T_world_instrument^-1 p_true(q)`` plus Gaussian noise of
    ``noise_mm`` per axis. Set-ups are labelled ``T1, T2, ...``.
    """
    if setups < 1 or poses < 1 or not noise_mm >= 0:
        raise ModelError(f"need setups >= 1, poses >= 1, noise >= 0; got {setups}, {poses}, "
                         f"{noise_mm}")
    truth = perturb_robot(robot, rng, ErrorPreset(preset))
    q_all, labels, points, poses_by_label = [], [], [], {}
    for k in range(setups):
        label = f"T{k + 1}"
        T = random_instrument_pose(rng)
        q = visible_configurations(truth, poses, rng)
        p_world = sphere_positions(truth, q)
        p_instrument = (p_world - T[:3, 3]) @ T[:3, :3]
        points.append(p_instrument + noise_mm * rng.normal(size=p_instrument.shape))
        q_all.append(q)
        labels += [label] * poses
        poses_by_label[label] = T
    return TrackerData(q=np.concatenate(q_all), setup=np.array(labels),
                       points_mm=np.concatenate(points), truth=truth,
                       T_world_instrument=poses_by_label, noise_mm=noise_mm)


def tracker_frame(robot: Robot, data: TrackerData):
    """The data as rows of the contract's point-measurement file (``placement, x, y, z`` and
    one column per joint in the robot file's units), as a pandas DataFrame."""
    import pandas as pd

    frame = pd.DataFrame({"placement": data.setup, "x": data.points_mm[:, 0],
                          "y": data.points_mm[:, 1], "z": data.points_mm[:, 2]})
    q_file = robot.to_file_units(data.q)
    for j, name in enumerate(robot.joint_names):
        frame[name] = q_file[:, j]
    return frame


# --------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class Accuracy:
    """Probe-position error after the best rigid alignment onto the truth, mm."""

    rms: float
    max: float


def evaluate(truth: Robot, positions: Callable[[np.ndarray], np.ndarray], q: np.ndarray
             ) -> Accuracy:
    """Accuracy of a model given by ``positions(q) -> (N, 3) mm`` (any world frame) against
    the true robot at configurations ``q`` (N, n), after the best rigid alignment."""
    errors = aligned_errors(positions(q), sphere_positions(truth, q))
    return Accuracy(rms=float(np.sqrt(np.mean(errors ** 2))), max=float(np.max(errors)))


def evaluation_configurations(robot: Robot, rng: np.random.Generator, count: int = 300
                              ) -> np.ndarray:
    """Random configurations within the joint limits (internal units) to judge models on."""
    return random_configurations(robot, count, rng)


# --------------------------------------------------------------------- FIGAROH
class SetupHandling(enum.Enum):
    """What FIGAROH (one unknown base frame per fit) is given of a multi-set-up data set."""

    FIRST_ONLY = "first"  # the rows of the first set-up only: what FIGAROH supports
    REGISTERED = "registered"  # every set-up moved into the first one's frame with the TRUE
    #                            tracker poses: information a real user does not have


def figaroh_rows(points_mm: np.ndarray, setup: np.ndarray, handling: SetupHandling,
                 T_world_instrument: dict[str, np.ndarray] | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The rows FIGAROH gets (indices into the data) and their points (mm) in one frame."""
    labels = list(dict.fromkeys(setup.tolist()))
    match handling:
        case SetupHandling.FIRST_ONLY:
            rows = np.flatnonzero(setup == labels[0])
            return rows, points_mm[rows]
        case SetupHandling.REGISTERED:
            if T_world_instrument is None:
                raise ModelError("registering the set-ups needs the instrument poses")
            T_first = T_world_instrument[labels[0]]
            moved = np.empty_like(points_mm)
            for label in labels:
                rows = setup == label
                T = np.linalg.solve(T_first, T_world_instrument[label])  # first <- this one
                moved[rows] = points_mm[rows] @ T[:3, :3].T + T[:3, 3]
            return np.arange(len(setup)), moved
    raise ModelError(f"unknown set-up handling {handling!r}")


def figaroh_config(data_file: Path, n_samples: int, estimation: dict | None) -> dict:
    """FIGAROH's unified configuration: the chain from ``universe`` to the probe link, all six
    placement errors per joint (``full_params``), one marker measuring x, y, z."""
    parameters = {"calibration_level": "full_params", "include_non_geometric": False}
    if estimation is not None:
        parameters["estimation"] = dict(estimation)
    return {
        "robot": {"name": "ur10"},
        "tasks": {"calibration": {
            "enabled": True,
            "parameters": parameters,
            "kinematics": {"base_frame": "universe", "tool_frame": PROBE_LINK},
            "measurements": {
                "markers": [{"name": "reflector", "reference_joint": "wrist_3_joint",
                             "measurable_dof": [True, True, True, False, False, False]}],
                "poses": {"base_pose": [0.0] * 6, "tool_pose": [0.0] * 6},
            },
            "data": {"source_file": str(data_file), "number_of_samples": n_samples},
        }},
    }


def tracker_calibration_class():
    """FIGAROH's ``BaseCalibration`` with the cost function of its class docstring (world
    frame position residuals, unit-aware weighting), as every FIGAROH robot example has."""
    from figaroh.calibration.base_calibration import BaseCalibration
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    class TrackerCalibration(BaseCalibration):
        def cost_function(self, var):
            estimated = calc_updated_fkm(self.model, self.data, var, self.q_measured,
                                         self.calib_config)
            residuals = self._compute_logmap_residuals(self.PEE_measured, estimated,
                                                       position_frame="world")
            return self.apply_measurement_weighting(residuals)

    return TrackerCalibration


def write_figaroh_csv(path: Path, joint_names: list[str], q: np.ndarray,
                      points_mm: np.ndarray) -> None:
    """FIGAROH's data file: ``x1, y1, z1`` in m and one column per joint in rad."""
    import pandas as pd

    if q.ndim != 2 or q.shape[1] != len(joint_names):
        raise ModelError(f"joint values of shape {q.shape} for the {len(joint_names)} joints "
                         f"of the URDF ({', '.join(joint_names)})")

    frame = pd.DataFrame(points_mm / MM_PER_M, columns=["x1", "y1", "z1"])
    for j, name in enumerate(joint_names):
        frame[name] = q[:, j]
    frame.to_csv(path, index=False, float_format="%.17g")


@dataclass(frozen=True)
class FigarohResult:
    """FIGAROH's calibration and what it reports.

    ``positions(q)``: probe points (N, 3) mm of the calibrated robot in its base frame, for
    internal joint values q (N, n). ``seconds`` (wall) and ``cpu_seconds`` (this process):
    end to end (robot model, files, configuration, parameter selection, fit, evaluation and
    report), FIGAROH's import excluded (``stage_seconds["import"]``).
    ``parameters`` / ``std``: FIGAROH's identified values and standard deviations (m, rad),
    by its names. ``rmse_mm``: its fit residual (per-sample position norm, RMS).
    ``converged``: scipy's ``least_squares`` success flag of the final fit; ``status``
    FIGAROH's ("CALIBRATED" or "FAILED"). ``absorbed``: parameters it dropped as not
    identifiable on the data; ``estimation_report``: its record of the parameter selection
    (method, noise, dependent parameters, ...); ``report``: its printed quality report.
    """

    positions: Callable[[np.ndarray], np.ndarray]
    seconds: float
    cpu_seconds: float
    stage_seconds: dict[str, float]
    parameters: dict[str, float]
    std: dict[str, float]
    converged: bool
    status: str
    message: str
    function_evaluations: int
    rmse_mm: float
    rows: int
    handling: SetupHandling
    condition_number: float
    excluded_samples: list[int] = field(default_factory=list)
    absorbed: list[str] = field(default_factory=list)
    estimation_report: dict = field(default_factory=dict)
    report: str = ""


def import_figaroh() -> float:
    """Import FIGAROH (once per process); returns the seconds it took."""
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import figaroh.calibration.base_calibration  # noqa: F401
            import figaroh.tools.load_robot  # noqa: F401
    except ImportError:
        raise missing_extra("figaroh") from None
    return time.perf_counter() - t0


def figaroh_positions(calibrator, x: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The calibrated robot's probe points (N, 3) mm in its base frame (FIGAROH's chain start,
    ``universe``: the fitted tracker pose left out) for internal joint values (N, n)."""
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    cfg = calibrator.calib_config
    names = list(cfg["param_name"])
    x_robot = np.array([0.0 if n.startswith("base_") else v for n, v in zip(names, x,
                                                                            strict=True)])

    def positions(q: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        q_full = np.tile(np.asarray(cfg["q0"], dtype=float), (len(q), 1))
        q_full[:, cfg["config_idx"]] = q
        flat = calc_updated_fkm(calibrator.model, calibrator.data, x_robot, q_full,
                                dict(cfg, NbSample=len(q)))
        return flat.reshape(3, len(q)).T * MM_PER_M

    return positions


def calibrate_with_figaroh(urdf_path: str | Path, q: np.ndarray, points_mm: np.ndarray,
                           setup: np.ndarray, *,
                           handling: SetupHandling = SetupHandling.FIRST_ONLY,
                           T_world_instrument: dict[str, np.ndarray] | None = None,
                           estimation: dict | None = None,
                           workdir: str | Path | None = None) -> FigarohResult:
    """FIGAROH's calibration of the robot of ``urdf_path`` (its ``probe`` link the measured
    point) from tracker points, as its documentation says to use it, timed end to end.

    ``q`` (N, n): joint values, rad, one column per joint of the URDF in its order (the
    UR10's six, as in optcal's robot file); ``points_mm`` (N, 3): the
    probe points in the tracker frame of their set-up, mm; ``setup`` (N,): set-up labels.
    FIGAROH fits one tracker pose: ``handling`` says which rows it gets (``T_world_instrument``,
    the true poses by label, is needed for ``REGISTERED``). ``estimation``: FIGAROH's
    ``parameters.estimation`` mapping (default: its default, ``structural``). Files go to
    ``workdir`` (default: a temporary folder).
    """
    import_seconds = import_figaroh()
    from figaroh.tools.load_robot import load_robot as figaroh_load_robot

    rows, points = figaroh_rows(np.asarray(points_mm, dtype=float), np.asarray(setup),
                                handling, T_world_instrument)
    with contextlib.ExitStack() as stack:
        folder = Path(workdir) if workdir else Path(stack.enter_context(
            tempfile.TemporaryDirectory(prefix="figaroh_")))
        stages = {"import": import_seconds}
        silence(stack)
        t0, cpu0 = time.perf_counter(), time.process_time()
        robot = figaroh_load_robot(str(urdf_path), load_by_urdf=True)
        joint_names = [str(n) for n in robot.model.names[1:]]
        data_file, config_file = folder / "tracker.csv", folder / "calibration.yaml"
        write_figaroh_csv(data_file, joint_names, np.asarray(q, dtype=float)[rows], points)
        config_file.write_text(yaml.safe_dump(figaroh_config(data_file, len(rows), estimation)))
        calibrator = tracker_calibration_class()(robot, str(config_file))
        calibrator.calib_config["known_baseframe"] = False  # the tracker pose
        calibrator.calib_config["known_tipframe"] = False  # the reflector offset
        t1 = time.perf_counter()
        calibrator.initialize()
        t2 = time.perf_counter()
        report = io.StringIO()
        with contextlib.redirect_stdout(report):
            result = calibrator.solve(plotting=False, enable_logging=False)
        t3, cpu3 = time.perf_counter(), time.process_time()
    stages.update(model_and_files=t1 - t0, initialize=t2 - t1, solve=t3 - t2)
    names = list(calibrator.calib_config["param_name"])
    metrics = calibrator.evaluation_metrics
    return FigarohResult(
        positions=figaroh_positions(calibrator, np.array(result.x)), seconds=t3 - t0,
        cpu_seconds=cpu3 - cpu0,
        stage_seconds=stages, parameters=dict(zip(names, map(float, result.x), strict=True)),
        std=dict(zip(names, map(float, calibrator.std_dev), strict=True)),
        converged=bool(result.success), status=str(calibrator.STATUS),
        message=str(result.message), function_evaluations=int(result.nfev),
        rmse_mm=float(metrics["rmse"]) * MM_PER_M, rows=len(rows), handling=handling,
        condition_number=float(metrics.get("condition_number", math.nan)),
        excluded_samples=list(metrics.get("excluded_samples", [])),
        absorbed=list(calibrator.calib_config.get("absorbed_param_name", [])),
        estimation_report=dict(calibrator.calib_config.get("estimation_report") or {}),
        report=report.getvalue())


def silence(stack: contextlib.ExitStack) -> None:
    """FIGAROH's warnings and log records off for the rest of ``stack``."""
    stack.enter_context(warnings.catch_warnings())
    warnings.simplefilter("ignore")
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    stack.callback(logging.disable, previous)


# --------------------------------------------------------------------- FIGAROH's methods
FIGAROH_METHODS = ("structural", "excitation", "map", "map_cv", "cv_subset")
DEFAULT_METHODS = ("structural", "excitation", "map")


def figaroh_estimation(method: str, preset: str = "industrial") -> dict | None:
    """FIGAROH's ``parameters.estimation`` for one of its methods (its calibration_estimation
    guide): ``structural`` is its default (None); ``excitation``, ``map_cv`` and ``cv_subset``
    with its default settings; ``map`` with priors of the simulation preset's error sizes
    (the guide's "tolerances known" case: FIGAROH is told the true error distribution)."""
    match method:
        case "structural":
            return None
        case "excitation" | "map_cv" | "cv_subset":
            return {"method": method}
        case "map":
            length_mm, angle_deg, _ = ErrorPreset(preset).sigmas
            rotation = math.radians(angle_deg)
            return {"method": "map", "priors": {"translation": length_mm / MM_PER_M,
                                                "rotation": rotation,
                                                "joint_offset": rotation}}
    raise ModelError(f"unknown FIGAROH method {method!r} (one of {', '.join(FIGAROH_METHODS)})")


# --------------------------------------------------------------------- the benchmark
@dataclass(frozen=True)
class Row:
    """One line of the table."""

    seed: int
    model: str
    given: str
    parameters: int | None
    accuracy: Accuracy
    seconds: float | None
    cpu_seconds: float | None
    converged: bool | None
    note: str = ""


def figaroh_rows_for_seed(seed: int, robot: Robot, urdf: Path, data: TrackerData,
                          q_eval: np.ndarray, methods: tuple[str, ...], preset: str
                          ) -> list[Row]:
    """FIGAROH with every method and set-up handling on one data set."""
    from figaroh.utils.error_handling import CalibrationError

    out = []
    for handling in SetupHandling:
        rows = np.flatnonzero(data.setup == data.setup[0]) if \
            handling is SetupHandling.FIRST_ONLY else np.arange(len(data.setup))
        given = f"{len(rows)} pts, " + ("set-up T1 only" if handling is
                                        SetupHandling.FIRST_ONLY else "all, true registration")
        for method in methods:
            try:
                result = calibrate_with_figaroh(urdf, data.q, data.points_mm, data.setup,
                                                handling=handling,
                                                T_world_instrument=data.T_world_instrument,
                                                estimation=figaroh_estimation(method, preset))
            except CalibrationError as exc:  # FIGAROH refused the data: a row that says so
                failed = Accuracy(math.nan, math.nan)
                out.append(Row(seed, f"FIGAROH {method}", given, None, failed, None, None,
                               False, " ".join(str(exc).split())[:120]))
                continue
            out.append(Row(seed, f"FIGAROH {method}", given, len(result.parameters),
                           evaluate(data.truth, result.positions, q_eval), result.seconds,
                           result.cpu_seconds, result.converged))
    return out


def print_table(rows: list[Row]) -> None:
    print(f"{'seed':>4}  {'model':<22} {'data given':<32} {'par':>4} {'RMS mm':>9} "
          f"{'max mm':>9} {'wall s':>7} {'cpu s':>7}  converged")
    for r in rows:
        par = "" if r.parameters is None else str(r.parameters)
        wall = "" if r.seconds is None else f"{r.seconds:.2f}"
        cpu = "" if r.cpu_seconds is None else f"{r.cpu_seconds:.2f}"
        conv = "" if r.converged is None else ("yes" if r.converged else "NO")
        print(f"{r.seed:>4}  {r.model:<22} {r.given:<32} {par:>4} {r.accuracy.rms:9.4f} "
              f"{r.accuracy.max:9.4f} {wall:>7} {cpu:>7}  {conv}" + (f"  {r.note}" if r.note
                                                                       else ""))


def print_summary(rows: list[Row]) -> None:
    """Per model and data: RMS over the seeds of the RMS errors, worst max, median times."""
    print("\nover the seeds: RMS of the RMS errors, worst max, median wall and cpu time")
    keys = list(dict.fromkeys((r.model, r.given) for r in rows))
    for model, given in keys:
        group = [r for r in rows if (r.model, r.given) == (model, given)]
        rms = math.sqrt(sum(r.accuracy.rms ** 2 for r in group) / len(group))
        worst = max(r.accuracy.max for r in group)
        print(f"  {model:<22} {given:<32} {rms:9.4f} {worst:9.4f} "
              f"{median_text([r.seconds for r in group]):>7} "
              f"{median_text([r.cpu_seconds for r in group]):>7}")


def median_text(values: list[float | None]) -> str:
    known = [v for v in values if v is not None]
    return f"{float(np.median(known)):.2f}" if known else ""


def write_data(folder: Path, seed: int, robot: Robot, urdf: Path, data: TrackerData) -> None:
    """The nominal robot file and URDF, the tracker data as a measurement file of the contract
    (``seedS.csv``) and the true robot (``seedS_true.yaml``) into ``folder``."""
    import shutil

    from optcal.files.measurements import write_table
    from optcal.model.robot import save_robot

    folder.mkdir(parents=True, exist_ok=True)
    save_robot(robot, folder / "ur10.yaml")
    shutil.copyfile(urdf, folder / urdf.name)
    write_table(tracker_frame(robot, data), folder / f"seed{seed}.csv")
    save_robot(data.truth, folder / f"seed{seed}_true.yaml")


# a tracker fit: (nominal, data) -> (positions(q) mm, seconds end to end); positions in any
# world frame, for internal joint values (N, n)
OptcalFit = Callable[[Robot, TrackerData], tuple[Callable[[np.ndarray], np.ndarray], float]]


def optcal_fit(nominal: Robot, data: TrackerData
               ) -> tuple[Callable[[np.ndarray], np.ndarray], float]:
    """optcal's fit of FIGAROH's data (an ``OptcalFit``): the whole ``identify()`` call, its
    per-process caches (the IPOPT problem) cleared first, as FIGAROH builds its model for
    every fit; the compiled kinematics is loaded from the disk cache."""
    from optcal.files.measurements import make_measurements
    from optcal.identify import identify
    from optcal.identify.solvers import ipopt

    meas = make_measurements(data.q, placement=data.setup, point=data.points_mm,
                             robot=nominal)
    ipopt._NLP_CACHE.clear()
    t0 = time.perf_counter()
    result = identify(nominal, meas, validation=False)
    seconds = time.perf_counter() - t0
    return (lambda q: sphere_positions(result.robot, q)), seconds


def optcal_rows(seed: int, robot: Robot, data: TrackerData, q_eval: np.ndarray,
                fit: OptcalFit) -> list[Row]:
    """optcal on the first set-up only (FIGAROH's data exactly) and on every set-up (each
    set-up's pose an unknown: no registration needed)."""
    out = []
    first = data.setup == data.setup[0]
    for rows, given in ((first, f"{int(first.sum())} pts, set-up T1 only"),
                        (np.ones(len(first), dtype=bool), f"{len(first)} pts, all set-ups")):
        part = TrackerData(data.q[rows], data.setup[rows], data.points_mm[rows], data.truth,
                           data.T_world_instrument, data.noise_mm)
        cpu0 = time.process_time()
        positions, seconds = fit(robot, part)
        out.append(Row(seed, "optcal", given, None, evaluate(data.truth, positions, q_eval),
                       seconds, time.process_time() - cpu0, None))
    return out


def describe_given(given: str) -> str:
    """A row's ``given`` (FIGAROH's data) in words: 'the 40 points of set-up T1', ..."""
    points = given.split()[0]
    return (f"the {points} points of set-up T1" if "T1 only" in given else
            f"all {points} points registered with the true tracker poses")


def seed_rms(group: list[Row]) -> float:
    """RMS over the rows (seeds) of their RMS errors, mm."""
    return math.sqrt(sum(r.accuracy.rms ** 2 for r in group) / len(group))


def compare(rows: list[Row], against: SetupHandling) -> dict | str:
    """optcal against FIGAROH's most accurate method given the data ``against`` says: the
    figures (``best``, ``given``, RMS over the seeds ``optcal_mm`` / ``figaroh_mm``, median
    wall times ``optcal_s`` / ``figaroh_s``, ``accuracy`` and ``speed`` ratios, ``ok``), or
    why there is nothing to compare."""
    tag = "T1 only" if against is SetupHandling.FIRST_ONLY else "true registration"
    figaroh = [r for r in rows if r.model.startswith("FIGAROH") and tag in r.given]
    ours = [r for r in rows if r.model == "optcal"
            and ("T1 only" in r.given) == (against is SetupHandling.FIRST_ONLY)]
    if not ours:
        return "optcal's tracker fit is not wired in (run(optcal_fit=...))"
    failed = {r.model for r in figaroh if r.seconds is None}
    methods = [m for m in dict.fromkeys(r.model for r in figaroh) if m not in failed]
    if not methods:
        return f"FIGAROH failed with every method on {tag}"
    best = min(methods, key=lambda m: seed_rms([r for r in figaroh if r.model == m]))
    reference = [r for r in figaroh if r.model == best]
    optcal_s = float(np.median([r.seconds for r in ours]))
    figaroh_s = float(np.median([r.seconds for r in reference]))
    accuracy, speed = seed_rms(ours) / seed_rms(reference), figaroh_s / optcal_s
    return {"best": best, "given": reference[0].given, "optcal_mm": seed_rms(ours),
            "figaroh_mm": seed_rms(reference), "optcal_s": optcal_s, "figaroh_s": figaroh_s,
            "accuracy": accuracy, "speed": speed, "ok": accuracy <= 1.0 and speed >= 10.0}


def judge(rows: list[Row], against: SetupHandling) -> bool:
    """The target against FIGAROH's most accurate method given the data ``against`` says:
    RMS over the seeds at most FIGAROH's, median wall time at least 10x shorter; missed when
    there is nothing to compare (optcal's fit not run, FIGAROH failed with every method)."""
    c = compare(rows, against)
    if isinstance(c, str):
        print(f"\ntarget not judged (a miss): {c}: FAIL")
        return False
    print(f"\ntarget against {c['best']} ({c['given']}): accuracy ratio optcal/FIGAROH "
          f"{c['accuracy']:.3f} (<= 1), speed ratio FIGAROH/optcal {c['speed']:.1f}x (>= 10): "
          + ("PASS" if c["ok"] else "FAIL"))
    return c["ok"]


@dataclass(frozen=True)
class Outcome:
    """A side-by-side run: its exit status, table rows, settings and the comparisons."""

    status: int
    rows: list[Row]
    args: argparse.Namespace
    fk_mm: float
    judged: dict | str
    other: dict | str

    def figaroh_text(self) -> str:
        """FIGAROH's figures by the data it was given, one clause each."""
        parts = []
        for given in dict.fromkeys(r.given for r in self.rows if r.model.startswith("FIGAROH")):
            group = [r for r in self.rows if r.given == given and r.model.startswith("FIGAROH")]
            methods = []
            for model in dict.fromkeys(r.model for r in group):
                mine = [r for r in group if r.model == model]
                if any(r.seconds is None for r in mine):
                    methods.append(f"{model.removeprefix('FIGAROH ')} refused the data")
                    continue
                methods.append(f"{model.removeprefix('FIGAROH ')} {seed_rms(mine):.4f} mm in "
                               f"{float(np.median([r.seconds for r in mine])):.2f} s")
            parts.append(f"given {describe_given(given)}: " + ", ".join(methods))
        return "; ".join(parts)

    def summary(self) -> str:
        a = self.args
        nominal = seed_rms([r for r in self.rows if r.model == "nominal"])
        return (f"FIGAROH on simulated laser-tracker points of a UR10 (example-robot-data URDF "
                f"with a probe link; {a.setups} set-ups x {a.poses} poses, {a.noise} mm noise "
                f"per axis, {a.preset} preset, seeds {a.seeds}): probe-position RMS error "
                f"after the best rigid alignment over {a.eval} random configurations (RMS over "
                f"the seeds; median wall time), nominal {nominal:.3f} mm; "
                f"{self.figaroh_text()}. optcal import-urdf's robot agrees with Pinocchio on "
                f"the URDF to {self.fk_mm:.1e} mm. {self.comparison_text()}")

    def comparison_text(self) -> str:
        """optcal against FIGAROH's most accurate method, judged and for information."""
        parts = []
        for c, what in ((self.judged, "judged"), (self.other, "for information")):
            if isinstance(c, str):
                parts.append(f"{what}: not compared ({c})")
                continue
            data = ("the same data" if "T1 only" in c["given"] else
                    "optcal: the same points, each set-up's pose an unknown")
            parts.append(f"given {describe_given(c['given'])} ({data}; {what}): optcal "
                         f"{c['optcal_mm']:.4f} mm in {1e3 * c['optcal_s']:.0f} ms against "
                         f"{c['best']} {c['figaroh_mm']:.4f} mm in {c['figaroh_s']:.2f} s "
                         f"(accuracy ratio {c['accuracy']:.2f}, {c['speed']:.0f}x faster)")
        return ("Against FIGAROH (its most accurate method; RMS over the seeds, median wall "
                "time end to end): " + "; ".join(parts) + ".")


def run(argv: list[str] | None = None, optcal_fit: OptcalFit | None = None) -> Outcome:
    """The side-by-side run; with ``optcal_fit`` optcal's rows and the judged target."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    parser.add_argument("--setups", type=int, default=2)
    parser.add_argument("--poses", type=int, default=40, help="poses per set-up")
    parser.add_argument("--noise", type=float, default=0.02, help="mm per axis, 1 sigma")
    parser.add_argument("--preset", default="industrial", choices=[p.value for p in ErrorPreset])
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                        help=f"FIGAROH methods, of {', '.join(FIGAROH_METHODS)}")
    parser.add_argument("--eval", type=int, default=300, help="configurations to judge on")
    parser.add_argument("--data-out", metavar="DIR",
                        help="also write ur10.yaml, the URDF and per seed the tracker data "
                        "(contract format, seedS.csv) and the true robot (seedS_true.yaml)")
    parser.add_argument("--judge-against", default=SetupHandling.FIRST_ONLY.value,
                        choices=[h.value for h in SetupHandling],
                        help="the data of the judged comparison (default: the first set-up "
                        "only, the same data for both; the other comparison, optcal on all "
                        "set-ups against FIGAROH given them registered with the TRUE tracker "
                        "poses, is printed for information)")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    methods = tuple(m.strip() for m in args.methods.split(","))
    for m in methods:
        figaroh_estimation(m, args.preset)  # fail early on a bad name
    print(f"FIGAROH side by side: UR10, {args.setups} set-ups x {args.poses} poses, "
          f"{args.noise} mm noise, preset {args.preset}; load: {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    print(f"FIGAROH imported in {import_figaroh():.2f} s (not counted in its times)")
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="figaroh_side_") as folder:
        robot, urdf = import_ur10(folder)
        fk = fk_difference(robot, urdf, np.random.default_rng(0))
        print(f"optcal import-urdf: FK of {robot.name} against Pinocchio on the URDF, "
              f"300 configurations: max {fk:.1e} mm")
        for seed in seeds:
            data = simulate_tracker_data(robot, np.random.default_rng(seed), args.setups,
                                         args.poses, args.noise, args.preset)
            q_eval = evaluation_configurations(robot, np.random.default_rng(10_000 + seed),
                                               args.eval)
            if args.data_out:
                write_data(Path(args.data_out), seed, robot, urdf, data)
            nominal = evaluate(data.truth, lambda q: sphere_positions(robot, q), q_eval)
            rows.append(Row(seed, "nominal", "", None, nominal, None, None, None))
            if optcal_fit is not None:
                rows += optcal_rows(seed, robot, data, q_eval, optcal_fit)
            rows += figaroh_rows_for_seed(seed, robot, urdf, data, q_eval, methods,
                                          args.preset)
    print()
    print_table(rows)
    print_summary(rows)
    judged = SetupHandling(args.judge_against)
    other = next(h for h in SetupHandling if h is not judged)
    print("for information:", end="")
    judge(rows, other)
    status = 0 if judge(rows, judged) else 1
    return Outcome(status, rows, args, fk, compare(rows, judged), compare(rows, other))


TARGET = "optcal against FIGAROH: equal or better accuracy, >= 10x faster"


def main(argv: list[str] | None = None) -> int:
    """FIGAROH and optcal side by side, the target judged (exit 1 when missed or when
    FIGAROH is not installed)."""
    targets = Targets("figaroh_side")
    if not targets.needs("figaroh", TARGET, "pip install -e '.[figaroh]'"):
        return targets.finish(None)
    try:
        ur10_urdf_source()
    except ModelError as exc:
        targets.unjudged(TARGET, str(exc))
        return targets.finish(None)
    outcome = run(argv, optcal_fit=optcal_fit)
    targets.check(f"{TARGET} (its table above)", outcome.status == 0)
    return targets.finish(outcome.summary())


if __name__ == "__main__":
    sys.exit(main())
