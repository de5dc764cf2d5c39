"""The state of a capture: readings of the planned touches, their flags, DATA.csv, the end.

Every recorded reading rewrites DATA.csv (the measurement format, atomically), so that a
crash, a closed tab or a kill loses nothing; a session started on an existing DATA.csv of the
same plan resumes at the first touch not yet recorded, with every touch it holds (a file
most of whose touches are off plan is refused as another plan's). A flagged reading is
recorded all the same (nothing the operator did is lost) and stays flagged until it is
touched again; a reading off plan (its sphere centre near no planned touch of its placement:
mistyped, or of another plan) is flagged and left out of the checks of the others. Typed
readings outside the robot's joint limits are refused. When
every planned touch is recorded and none is flagged, or when the operator says so, the
identification runs in the background and writes the calibrated robot, the JSON result and
the PDF report.

The methods ``state``, ``record`` and ``finish`` answer ``GET /api/state``, ``POST
/api/touch`` and ``POST /api/finish``; a bad request raises ``RequestError`` (one line, HTTP
400).
"""

from __future__ import annotations

import enum
import math
import threading
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from optcal.capture.checks import CheckReport, Flag, FlagKind, Reading, Stage, check_readings
from optcal.capture.plan import (
    CapturePlan,
    PlannedTouch,
    TouchKey,
    face_of,
    face_slot,
    file_values,
    key_dict,
    slot_label,
)
from optcal.capture.readings import ReadingError, check_joint_values, parse_joint_text
from optcal.capture.sources import ManualSource, SourceError
from optcal.exceptions import DataError, OptcalError
from optcal.files.plate import Plate, hole_id
from optcal.model.robot import Robot

# A reading whose sphere centre (nominal) is farther than this from every planned touch of its
# placement touched no hole of the plan; generous, for a plate file placed a few cm off.
OFF_PLAN_MM = 100.0
FOREIGN_MIN_TOUCHES = 3  # touches off plan, and more than half, make DATA.csv another plan's
TOUCH_KEYS = ("placement", "hole", "touch")


class RequestError(OptcalError):
    """A request the session refuses (HTTP 400), with a one-line reason."""


class CalibrationStatus(enum.Enum):
    NOT_STARTED = "not_started"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class Outputs:
    """The files a capture writes: DATA.csv after every touch, the rest at the end."""

    data: Path
    calibrated: Path
    json: Path
    report: Path

    @classmethod
    def beside(cls, data: str | Path, calibrated: str | Path | None = None) -> Outputs:
        """DATA.csv and, next to it, DATA_calibrated.yaml, DATA_result.json, DATA_report.pdf
        (``calibrated`` overrides the first)."""
        data = Path(data)
        stem = data.with_suffix("")
        return cls(data=data,
                   calibrated=Path(calibrated) if calibrated else
                   stem.with_name(stem.name + "_calibrated.yaml"),
                   json=stem.with_name(stem.name + "_result.json"),
                   report=stem.with_name(stem.name + "_report.pdf"))


@dataclass
class _Recorded:
    q_file: tuple[float, ...]  # robot units, as written to DATA.csv
    q: np.ndarray  # internal units
    reads: int  # readings of this touch so far (the simulator's attempt counter)


class CaptureSession:
    """A capture of ``plan`` into ``outputs.data``; thread-safe."""

    def __init__(self, robot: Robot, plan: CapturePlan, plate: Plate | None,
                 outputs: Outputs, source=None, robot_file: str = "ROBOT.yaml",
                 plate_file: str | None = None, log=None):
        self.robot, self.plan, self.plate, self.outputs = robot, plan, plate, outputs
        self.source = source if source is not None else ManualSource()
        self.robot_file, self.plate_file = robot_file, plate_file
        self._log = log or (lambda message: None)
        self._lock = threading.RLock()
        self._recorded: dict[TouchKey, _Recorded] = {}
        self._resumed = 0
        self._version = 0  # bumped by every recorded reading
        self._calibration: dict = {"status": CalibrationStatus.NOT_STARTED.value}
        self._calibrated_version = -1
        self._thread: threading.Thread | None = None
        self._planned_centres = _planned_centres(robot, plan)
        self._resume()
        self._report = self._check()

    # ----------------------------------------------------------------- the API
    @property
    def resumed(self) -> int:
        """Touches found in DATA.csv when the session started."""
        return self._resumed

    def next_touch(self) -> PlannedTouch | None:
        """The first planned touch not yet recorded."""
        with self._lock:
            return next((t for t in self.plan.touches if t.key not in self._recorded), None)

    def state(self) -> dict:
        """``GET /api/state``: done, total, next, flags (contract) and what the page shows."""
        with self._lock:
            flags = self._report.flags
            nxt = self.next_touch()
            return {
                "done": len(self._recorded), "total": len(self.plan),
                "next": None if nxt is None else self._planned(nxt),
                "flags": [dict(f.to_dict(), planned=self._planned(self.plan.find(key)))
                          for key, f in flags.items()],
                "touches": [self._touch_state(t) for t in self.plan.touches],
                "robot": {"name": self.robot.name, "joints": list(self.robot.joint_names),
                          "units": self._units()},
                "plate": _plate_outline(self.plate),
                "source": {"kind": self.source.kind.value, "label": self.source.label,
                           "reads": self.source.kind.value != "manual"},
                "files": {"plan": Path(self.plan.file).name, "data": self.outputs.data.name},
                "check": self._report.to_dict(),
                "calibration": self._calibration_state(),
            }

    def record(self, payload) -> dict:
        """``POST /api/touch``: record one reading; RequestError for a bad request (nothing
        is recorded then), SourceError when the source cannot read."""
        if not isinstance(payload, dict):
            raise RequestError("the body must be a JSON object")
        unknown = sorted(set(payload) - set(TOUCH_KEYS) - {"plane", "joints", "text"})
        if unknown:
            raise RequestError(f"unknown key '{unknown[0]}' (expected placement, hole (or "
                               "plane), touch, and joints or text)")
        if "joints" in payload and "text" in payload:
            raise RequestError("give either 'joints' or 'text', not both")
        with self._lock:
            touch = self._target(payload)
            old = self._recorded.get(touch.key)
            reads = 0 if old is None else old.reads
            if "joints" in payload or "text" in payload:
                q_file = self._values(payload)
                self._check_limits(q_file)
                q = self.robot.to_internal(np.array(q_file))
            else:
                try:
                    q = np.asarray(self.source.read(touch, reads), dtype=float)
                except SourceError as exc:
                    if isinstance(self.source, ManualSource):
                        raise RequestError(str(exc)) from None
                    raise
                q_file = tuple(float(v) for v in self.robot.to_file_units(q))
            self._recorded[touch.key] = _Recorded(q_file, q, reads + 1)
            try:
                self._write_data()
            except BaseException:
                _restore(self._recorded, touch.key, old)
                raise
            self._version += 1
            self._report = self._check()
            flag = self._report.flags.get(touch.key)
            done = len(self._recorded)
            self._log(f"recorded {touch.label()} ({done} of {len(self.plan)})"
                      + (f": flagged, {flag.reason}" if flag else ""))
            if done == len(self.plan) and not self._report.flags:
                self._start_calibration(automatic=True)
            return {"accepted": flag is None, "flag": None if flag is None else flag.reason,
                    "done": done, "touch": key_dict(touch.key),
                    "joints": list(q_file), "flags": len(self._report.flags)}

    def finish(self) -> dict:
        """``POST /api/finish``: run the identification on what is recorded (in the
        background); the state's ``calibration`` tells when it is done."""
        with self._lock:
            if not self._recorded:
                raise RequestError("nothing recorded yet: record some touches first")
            started = self._start_calibration(automatic=False)
            return {"started": started, "calibration": self._calibration_state()}

    def wait(self, timeout: float | None = None) -> dict:
        """Wait for a running identification; its state."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        with self._lock:
            return self._calibration_state()

    def report_file(self) -> Path | None:
        """The PDF report once an identification has written it."""
        with self._lock:
            done = self._calibration.get("status") == CalibrationStatus.DONE.value
            return self.outputs.report if done and self.outputs.report.is_file() else None

    def close(self) -> None:
        self.source.close()

    # ----------------------------------------------------------------- requests
    def _target(self, payload: dict) -> PlannedTouch:
        """The planned touch a request names (placement, hole, touch; a face touch:
        placement, plane, touch, hole empty or left out), or the next one."""
        plane = payload.get("plane", "")
        if not isinstance(plane, (str, int, float)) or isinstance(plane, bool):
            raise RequestError("'plane' must be text (a face id) or a number")
        plane = hole_id(plane) if str(plane).strip() else ""
        if plane:
            if str(payload.get("hole", "")).strip():
                raise RequestError("give 'hole' or 'plane', not both (a face touch has no "
                                   "hole)")
            payload = dict(payload, hole="")
        given = [k for k in TOUCH_KEYS if k in payload]
        if not given and not plane:
            touch = self.next_touch()
            if touch is None:
                raise RequestError("every planned touch is recorded: give placement, hole "
                                   "and touch to touch one again")
            return touch
        if len(given) != len(TOUCH_KEYS):
            missing = [k for k in TOUCH_KEYS if k not in payload]
            raise RequestError(f"give placement, hole and touch together ('{missing[0]}' "
                               "is missing)")
        placement, hole, number = (payload[k] for k in TOUCH_KEYS)
        if not isinstance(placement, str) or isinstance(hole, bool) \
                or not isinstance(hole, (str, int, float)):
            raise RequestError("'placement' must be text and 'hole' text or a number")
        number = _touch_number(number)
        key = (placement.strip(), face_slot(plane) if plane else hole_id(hole), number)
        touch = self.plan.find(key)
        if touch is None:
            raise RequestError(f"no planned touch placement {key[0]}, {slot_label(key[1])}, "
                               f"touch {key[2]} in {Path(self.plan.file).name}")
        return touch

    def _values(self, payload: dict) -> tuple[float, ...]:
        names, n = self.robot.joint_names, self.robot.n_joints
        try:
            if "joints" in payload:
                return check_joint_values(payload["joints"], n, names)
            return parse_joint_text(payload["text"], n, names)
        except ReadingError as exc:
            raise RequestError(str(exc)) from None

    def _check_limits(self, q_file: tuple[float, ...]) -> None:
        """RequestError naming the first joint whose value (robot units) is outside the
        robot's limits."""
        lo, hi = (self.robot.to_file_units(v) for v in self.robot.joint_limits())
        for j, value in enumerate(q_file):
            if not lo[j] <= value <= hi[j]:
                unit = self._units()[j]
                raise RequestError(f"{self.robot.joint_names[j]}: {value:g} {unit} is outside "
                                   f"the robot's limits [{lo[j]:g}, {hi[j]:g}] {unit}")

    # ----------------------------------------------------------------- files
    def _write_data(self) -> None:
        """DATA.csv of every recorded touch, in the plan's order, written atomically."""
        from optcal.files.measurements import measurements_frame, write_table

        touches = [t for t in self.plan.touches if t.key in self._recorded]
        recorded = [self._recorded[t.key] for t in touches]
        frame = measurements_frame(self.robot, [t.placement for t in touches],
                                   [t.hole for t in touches], [t.touch for t in touches],
                                   np.array([r.q for r in recorded]))
        if any(t.plane for t in self.plan.touches):  # face touches: hole empty, plane the id
            frame.insert(list(frame.columns).index("hole") + 1, "plane",
                         [t.plane for t in touches])
        q_file = np.array([r.q_file for r in recorded])
        for j, name in enumerate(self.robot.joint_names):
            frame[name] = q_file[:, j]  # exactly the values read, in robot units
        write_table(frame, self.outputs.data)

    def _resume(self) -> None:
        """Load every touch of an existing DATA.csv, refusing one of another plan: touches
        the plan lacks, or most of its touches (at least ``FOREIGN_MIN_TOUCHES``) off
        plan."""
        from optcal.files.measurements import load_measurements

        path = self.outputs.data
        if not path.exists() or (path.is_file() and not path.read_text(
                encoding="utf-8-sig").strip()):
            return
        meas = load_measurements(path, self.robot, self.plate)
        if np.isnan(meas.touch).any():
            raise DataError(str(path), "does not belong to this plan: it has no touch "
                            "numbers", line=int(meas.lines[np.isnan(meas.touch)][0]),
                            column="touch")
        values = file_values(meas, self.robot)
        plane = meas.plane
        for k in range(len(meas)):
            key = (str(meas.placement[k]), face_slot(plane[k]) if plane[k] else
                   str(meas.hole[k]), int(meas.touch[k]))
            touch = self.plan.find(key)
            if touch is None:
                raise DataError(str(path), f"does not belong to this plan: placement "
                                f"{key[0]}, {slot_label(key[1])}, touch {key[2]} is not in "
                                f"{Path(self.plan.file).name}", line=int(meas.lines[k]))
            if key in self._recorded:
                raise DataError(str(path), f"touch {key[2]} of {slot_label(key[1])} "
                                f"(placement {key[0]}) is recorded twice",
                                line=int(meas.lines[k]))
            self._recorded[key] = _Recorded(tuple(float(v) for v in values[k]), meas.q[k], 1)
        distances = self._off_plan_mm(list(self._recorded))
        off_plan = [d for d in distances.values() if d > OFF_PLAN_MM]
        if len(off_plan) >= FOREIGN_MIN_TOUCHES and len(off_plan) > len(meas) / 2:
            raise DataError(str(path), f"does not belong to this plan: {len(off_plan)} of "
                            f"its {len(meas)} touches are more than {OFF_PLAN_MM:g} mm from "
                            "every planned touch of their placement (median "
                            f"{np.median(off_plan):.0f} mm)")
        self._resumed = len(self._recorded)

    # ----------------------------------------------------------------- checks
    def _check(self) -> CheckReport:
        """The flags of every recorded touch, in the plan's order: the touches off plan,
        then the checks of the others against each other."""
        touches = [t for t in self.plan.touches if t.key in self._recorded]
        distances = self._off_plan_mm([t.key for t in touches])
        off_plan = {key: _off_plan_flag(key, d) for key, d in distances.items()
                    if d > OFF_PLAN_MM}
        readings = [Reading(t.placement, t.key[1], t.touch, t.index, self._recorded[t.key].q)
                    for t in touches if t.key not in off_plan]
        report = check_readings(self.robot, self.plate, readings)
        flags = {**off_plan, **report.flags}
        order = {t.key: t.index for t in touches}
        return replace(report, flags=dict(sorted(flags.items(), key=lambda f: order[f[0]])))

    def _off_plan_mm(self, keys: list[TouchKey]) -> dict[TouchKey, float]:
        """Each recorded touch's distance (mm, nominal sphere centres) to the nearest planned
        touch of its placement."""
        from optcal.model.kinematics import sphere_positions

        if not keys:
            return {}
        centres = sphere_positions(self.robot, np.array([self._recorded[k].q for k in keys]))
        return {key: float(np.linalg.norm(self._planned_centres[key[0]] - centre,
                                          axis=1).min())
                for key, centre in zip(keys, centres, strict=True)}

    def _planned(self, touch: PlannedTouch) -> dict:
        return {"placement": touch.placement, "hole": touch.hole, "touch": touch.touch,
                "plane": touch.plane, "step": touch.step(),
                "joints": list(touch.q_file), "index": touch.index,
                "axis": [float(v) for v in touch.axis],
                "axis_plate": None if touch.axis_plate is None else
                [float(v) for v in touch.axis_plate],
                "tilt_deg": touch.tilt_deg}

    def _touch_state(self, touch: PlannedTouch) -> dict:
        recorded = self._recorded.get(touch.key)
        return dict(self._planned(touch), recorded=recorded is not None,
                    flagged=touch.key in self._report.flags,
                    reading=None if recorded is None else list(recorded.q_file))

    def _units(self) -> list[str]:
        angle = self.robot.angle_unit
        return [angle if j.is_revolute else "mm" for j in self.robot.joints]

    # ----------------------------------------------------------------- the end
    def _calibration_state(self) -> dict:
        out = dict(self._calibration)
        out["outdated"] = out["status"] == CalibrationStatus.DONE.value and \
            self._calibrated_version != self._version
        return out

    def _start_calibration(self, automatic: bool) -> bool:
        """Start the identification unless one is running or the data have not changed."""
        status = self._calibration["status"]
        if status == CalibrationStatus.RUNNING.value:
            return False
        if automatic and self._calibrated_version == self._version:
            return False
        self._calibration = {"status": CalibrationStatus.RUNNING.value,
                             "touches": len(self._recorded)}
        version = self._version
        self._thread = threading.Thread(target=self._calibrate, args=(version,),
                                        name="optcal-capture-identify", daemon=True)
        self._thread.start()
        return True

    def _calibrate(self, version: int) -> None:
        try:
            summary = run_identification(self.robot, self.plate, self.outputs,
                                         self.robot_file, self.plate_file)
            state = dict(summary, status=CalibrationStatus.DONE.value)
            self._log(f"identified from {summary['touches']} touches: wrote "
                      f"{self.outputs.calibrated}, {self.outputs.json}, {self.outputs.report}")
        except Exception as exc:  # reported on the page and the terminal, in one line
            message = " ".join(str(exc).split()) or type(exc).__name__
            state = {"status": CalibrationStatus.FAILED.value, "error": message}
            self._log(f"identification failed: {message}")
        with self._lock:
            self._calibration = state
            if state["status"] == CalibrationStatus.DONE.value:
                self._calibrated_version = version


def run_identification(robot: Robot, plate: Plate | None, outputs: Outputs,
                       robot_file: str, plate_file: str | None) -> dict:
    """``optcal identify`` on DATA.csv as written: the calibrated robot, the JSON result and
    the PDF report (next to DATA.csv). Returns a summary for the page (mm)."""
    import json

    from optcal.files.io_utils import atomic_write_texts, to_plain
    from optcal.files.measurements import load_measurements
    from optcal.identify import identify
    from optcal.model.robot import robot_to_yaml
    from optcal.reports.identify import write_identify_report

    meas = load_measurements(outputs.data, robot, plate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = identify(robot, meas, plate, leave_one_out=plate is not None)
    result = result.with_sections(
        robot_info={"name": robot.name, "file": str(robot_file)},
        data=dict(result.data, file=str(outputs.data)),
        plate=None if plate is None else dict(result.plate or {"used_pattern": False},
                                              file=str(plate_file)))
    doc = result.to_dict()
    write_identify_report(doc, outputs.report)
    atomic_write_texts({outputs.json: json.dumps(to_plain(doc), indent=1) + "\n",
                        outputs.calibrated: robot_to_yaml(result.robot,
                                                          result.calibration_section())})
    fit = result.fit
    validation = result.validation or {}
    return {"touches": len(meas), "rms_before_mm": fit.get("rms_before_mm"),
            "rms_after_mm": fit.get("rms_after_mm"), "n_outliers": fit.get("n_outliers"),
            "solver_status": result.status, "warnings": list(result.warnings),
            "validation": {k: v for k, v in validation.items() if isinstance(v, (int, float))},
            "report": "report.pdf", "files": {"calibrated": outputs.calibrated.name,
                                              "json": outputs.json.name,
                                              "report": outputs.report.name}}


def _touch_number(value) -> int:
    if isinstance(value, bool):
        raise RequestError(f"'touch' must be a whole number, got {value!r}")
    if isinstance(value, str):
        text = value.strip()
        if not (text.isascii() and text.isdigit()):
            raise RequestError(f"'touch' must be a whole number, got {value!r}")
        return int(text)
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    raise RequestError(f"'touch' must be a whole number, got {value!r}")


def _planned_centres(robot: Robot, plan: CapturePlan) -> dict[str, np.ndarray]:
    """The nominal sphere centres (K, 3) of each placement's planned touches, mm."""
    from optcal.model.kinematics import sphere_positions

    centres = sphere_positions(robot, np.array([t.q for t in plan.touches]))
    return {name: centres[[k for k, t in enumerate(plan.touches) if t.placement == name]]
            for name in dict.fromkeys(t.placement for t in plan.touches)}


def _off_plan_flag(key: TouchKey, distance: float) -> Flag:
    reason = (f"its sphere centre is {distance:.0f} mm from every planned touch of placement "
              f"{key[0]} (limit {OFF_PLAN_MM:g} mm): a reading of no planned "
              f"{'face' if face_of(key[1]) else 'hole'} (mistyped, or of another plan?); "
              "touch again")
    return Flag(key, FlagKind.OFF_PLAN, Stage.COARSE, distance, OFF_PLAN_MM, None, reason)


def _restore(recorded: dict, key: TouchKey, old) -> None:
    if old is None:
        recorded.pop(key, None)
    else:
        recorded[key] = old


def _plate_outline(plate: Plate | None) -> dict | None:
    """Hole positions (plate frame, mm) and sizes for the page's top view."""
    if plate is None:
        return None
    return {"name": plate.name,
            "holes": [{"id": h, "x": float(p[0]), "y": float(p[1])}
                      for h, p in plate.holes.items()],
            "hole_diameter": plate.hole_diameter, "sphere_diameter": plate.sphere_diameter,
            "max_tilt_deg": math.degrees(plate.max_tilt)}
