"""Where capture's joint readings come from: the page, the simulated true robot, a controller.

``--source manual`` (the operator types or pastes them), ``sim:TRUE.yaml`` (the true robot of
``optcal simulate`` seated at the planned orientation, the machinery of
``optcal.simulate.simulate_touches`` one touch at a time) or ``ur-rtde:HOST`` (a Universal
Robots controller's actual joint positions through the ``ur-rtde`` package, the optional
extra ``optcal[capture-ur]``). Every source returns internal joint values (rad, mm).
"""

from __future__ import annotations

import enum
import math
import os
import warnings
from dataclasses import dataclass, replace

import numpy as np

from optcal.capture.plan import PlannedTouch, TouchKey, face_slot
from optcal.defaults import JOINT_NOISE, SEAT_NOISE_MM
from optcal.exceptions import DataError, ModelError, OptcalError
from optcal.files.plate import Plate, hole_id
from optcal.model.robot import Robot, check_same_joints


class SourceError(OptcalError):
    """A source that cannot give a reading now (the controller went away, ...)."""


class SourceKind(enum.Enum):
    MANUAL = "manual"
    SIM = "sim"
    UR_RTDE = "ur-rtde"


@dataclass(frozen=True)
class SourceSpec:
    """``--source`` parsed: the kind and its argument (a file for sim, a host for ur-rtde)."""

    kind: SourceKind
    argument: str | None = None

    @classmethod
    def parse(cls, text: str) -> SourceSpec:
        kind, sep, argument = text.partition(":")
        try:
            source = SourceKind(kind.strip())
        except ValueError:
            raise DataError(None, f"--source {text!r}: expected manual, sim:TRUE.yaml or "
                            "ur-rtde:HOST") from None
        match source:
            case SourceKind.MANUAL:
                if sep:
                    raise DataError(None, f"--source {text!r}: manual takes no argument")
                return cls(source)
            case SourceKind.SIM | SourceKind.UR_RTDE:
                if not argument.strip():
                    what = "TRUE.yaml" if source is SourceKind.SIM else "HOST"
                    raise DataError(None, f"--source {text!r}: expected {kind}:{what}")
                return cls(source, argument.strip())


@dataclass(frozen=True)
class MisSeat:
    """A deliberately mis-seated touch of the simulator: its seated point moved by
    ``offset`` (world, mm) or, without one, by ``distance`` mm in a random direction."""

    key: TouchKey
    distance: float
    offset: tuple[float, float, float] | None = None

    @classmethod
    def parse(cls, text: str) -> MisSeat:
        """``PLACEMENT:HOLE:TOUCH=MM`` or ``PLACEMENT:HOLE:TOUCH=DX,DY,DZ`` (mm, world);
        ``@FACE`` for HOLE names a face touch (MM: the probe that far off the face)."""
        where, sep, amount = text.partition("=")
        parts = where.split(":")
        usage = (f"--sim-misseat {text!r}: expected PLACEMENT:HOLE:TOUCH=MM or "
                 "PLACEMENT:HOLE:TOUCH=DX,DY,DZ")
        if not sep or len(parts) != 3:
            raise DataError(None, usage)
        try:
            touch = int(parts[2])
            values = [float(v) for v in amount.split(",")]
        except ValueError:
            raise DataError(None, usage) from None
        if len(values) not in (1, 3) or not all(math.isfinite(v) for v in values):
            raise DataError(None, usage)
        slot = parts[1].strip()
        slot = face_slot(hole_id(slot[1:])) if slot.startswith("@") else hole_id(slot)
        key = (parts[0].strip(), slot, touch)
        if len(values) == 1:
            return cls(key, abs(values[0]))
        return cls(key, float(np.linalg.norm(values)), (values[0], values[1], values[2]))


class ManualSource:
    """Readings typed or pasted on the page: this source has none of its own."""

    kind = SourceKind.MANUAL
    label = "typed or pasted on the page"

    def read(self, touch: PlannedTouch, attempt: int) -> np.ndarray:
        raise SourceError("the manual source has no readings of its own: send the joint "
                          "values ('joints' or 'text')")

    def close(self) -> None:
        pass


class SimulatedSource:
    """The simulated true robot seated at the planned touch's orientation.

    Each reading is ``optcal.simulate.simulate_touches`` of the one planned touch: the true
    robot's sphere centre at the hole's seated point (plus ``seat_noise`` mm per axis), the
    flange orientation the nominal has at the planned joints, joint reading noise
    ``joint_noise`` (deg or mm). Reading ``attempt`` of touch ``index`` draws its noise from
    ``default_rng([seed, index, attempt])``, so a run and its resumed run read the same.
    ``misseats`` move the seated point of the first reading (attempt 0) of their touches.
    """

    kind = SourceKind.SIM

    def __init__(self, truth: Robot, nominal: Robot, plate: Plate, seed: int = 0,
                 seat_noise: float = SEAT_NOISE_MM, joint_noise: float = JOINT_NOISE,
                 misseats: tuple[MisSeat, ...] = (), file: str = "TRUE.yaml"):
        check_same_joints(truth, nominal, file)
        for flag, value in (("--seat-noise", seat_noise), ("--joint-noise", joint_noise)):
            if not (math.isfinite(value) and value >= 0):
                raise DataError(None, f"{flag} must be a finite number >= 0, got {value}")
        self.truth, self.nominal, self.plate = truth, nominal, plate
        self.seed, self.seat_noise, self.joint_noise = int(seed), seat_noise, joint_noise
        self.misseats = {m.key: m for m in misseats}
        self.label = f"simulated true robot ({os.path.basename(file)})"

    def read(self, touch: PlannedTouch, attempt: int) -> np.ndarray:
        from optcal.simulate import simulate_touches

        rng = np.random.default_rng([self.seed, touch.index, attempt])
        plate = self.plate
        misseat = self.misseats.get(touch.key) if attempt == 0 else None
        if touch.plane:
            plate, touch = self._face_stand_in(touch, misseat)
        elif misseat is not None:
            plate = _moved_hole(plate, touch, misseat, rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                exp = simulate_touches(self.truth, plate, rng,
                                       placements=[touch.placement],
                                       seat_noise=self.seat_noise,
                                       joint_noise=self.joint_noise,
                                       plan={(touch.placement, touch.hole): touch.q[None]},
                                       nominal=self.nominal)
            except OptcalError as exc:
                raise SourceError(f"the simulated robot cannot make {touch.label()}: "
                                  f"{exc}") from None
        return exp.q_recorded[0]

    def _face_stand_in(self, touch: PlannedTouch, misseat: MisSeat | None
                       ) -> tuple[Plate, PlannedTouch]:
        """A face touch as a hole touch: the plate with one hole whose seated point is the
        planned contact (the nominal sphere centre at the planned joints moved onto the
        face's sphere plane, then ``misseat.distance`` off it along the normal, or by its
        offset) and the touch of that hole."""
        from optcal.model.kinematics import sphere_positions

        plate = self.plate
        if touch.plane not in plate.faces:
            raise SourceError(f"the simulated robot cannot make {touch.label()}: face "
                              f"{touch.plane} is not declared in the plate file's faces:")
        n, d = plate.face_plane_world(touch.plane, touch.placement)
        y = sphere_positions(self.nominal, touch.q[None])[0]
        contact = y - (n @ y - d) * n
        if misseat is not None:
            contact = contact + (np.array(misseat.offset) if misseat.offset is not None
                                 else misseat.distance * n)
        T = plate.placements[touch.placement].T_world_plate()
        hole = T[:3, :3].T @ (contact - T[:3, 3]) - np.array([0.0, 0.0, plate.seat_height])
        stand_in = replace(plate, holes={"face": tuple(float(v) for v in hole)}, faces={})
        return stand_in, replace(touch, hole="face", plane="")

    def close(self) -> None:
        pass


def _moved_hole(plate: Plate, touch: PlannedTouch, misseat: MisSeat,
                rng: np.random.Generator) -> Plate:
    """A copy of the plate whose hole of ``touch`` is moved by the mis-seat's offset."""
    if misseat.offset is not None:
        offset = np.array(misseat.offset)
    else:
        direction = rng.normal(size=3)
        offset = misseat.distance * direction / np.linalg.norm(direction)
    R = plate.placements[touch.placement].T_world_plate()[:3, :3]
    moved = np.array(plate.holes[touch.hole]) + R.T @ offset
    return replace(plate, holes={**plate.holes, touch.hole: tuple(float(v) for v in moved)})


class URRTDESource:
    """A Universal Robots controller: ``rtde_receive.RTDEReceiveInterface(host)``'s
    ``getActualQ()`` (rad) at the moment of the reading."""

    kind = SourceKind.UR_RTDE

    def __init__(self, host: str, robot: Robot):
        if robot.n_joints != 6 or robot.has_prismatic:
            raise ModelError(f"--source ur-rtde reads 6 revolute joints; the robot "
                             f"'{robot.name}' has {robot.n_joints} joints"
                             + (" with a prismatic one" if robot.has_prismatic else ""))
        try:
            import rtde_receive
        except ImportError:
            raise OptcalError("--source ur-rtde needs the ur-rtde package, which is not "
                              "installed: pip install 'optcal[capture-ur]'") from None
        self.host = host
        self.label = f"UR controller at {host} (RTDE)"
        try:
            with _quiet_stderr():  # the library prints its own connection errors
                self._receive = rtde_receive.RTDEReceiveInterface(host)
        except RuntimeError as exc:
            raise OptcalError(f"--source ur-rtde:{host}: the controller does not answer "
                              f"({' '.join(str(exc).split())})") from None

    def read(self, touch: PlannedTouch, attempt: int) -> np.ndarray:
        try:
            with _quiet_stderr():
                if not self._receive.isConnected():
                    self._receive.reconnect()
                q = np.asarray(self._receive.getActualQ(), dtype=float)
        except RuntimeError as exc:
            raise SourceError(f"the controller at {self.host} does not answer "
                              f"({' '.join(str(exc).split())})") from None
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SourceError(f"the controller at {self.host} sent {q.size} joint values "
                              "instead of 6 finite ones")
        return q

    def close(self) -> None:
        try:
            self._receive.disconnect()
        except RuntimeError:
            pass


class _quiet_stderr:
    """Send file descriptor 2 to /dev/null for the duration (C++ libraries print there)."""

    def __enter__(self):
        self._saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)

    def __exit__(self, *exc):
        os.dup2(self._saved, 2)
        os.close(self._saved)


def make_source(spec: SourceSpec, robot: Robot, plate: Plate | None, *, seed: int = 0,
                seat_noise: float = SEAT_NOISE_MM, joint_noise: float = JOINT_NOISE,
                misseats: tuple[MisSeat, ...] = ()):
    """The source of ``spec``; the simulator needs the plate."""
    if misseats and spec.kind is not SourceKind.SIM:
        raise DataError(None, "--sim-misseat needs --source sim:TRUE.yaml")
    match spec.kind:
        case SourceKind.MANUAL:
            return ManualSource()
        case SourceKind.SIM:
            from optcal.model.robot import load_robot

            if plate is None:
                raise DataError(None, "--source sim:TRUE.yaml needs --plate (the simulated "
                                "robot seats the probe in the plate's holes)")
            truth = load_robot(spec.argument)
            return SimulatedSource(truth, robot, plate, seed=seed, seat_noise=seat_noise,
                                   joint_noise=joint_noise, misseats=misseats,
                                   file=spec.argument)
        case SourceKind.UR_RTDE:
            return URRTDESource(spec.argument, robot)
