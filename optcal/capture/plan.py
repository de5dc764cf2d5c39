"""The plan as capture sees it: the planned touches in order, with their stylus directions.

A plan file has the measurement file's columns (placement, hole, touch, one per joint) plus,
as ``optcal plan`` writes them, ``tilt_deg`` and the stylus direction ``axis_x,axis_y,axis_z``
in the world frame. Where those are missing they come from the nominal robot at the planned
joints. A row with a ``plane`` id (``hole`` empty) is a face touch: the probe rests on that
face. Its key holds ``face_slot(id)`` where a hole touch's holds the hole id (no hole id
starts with the slot's mark, hole ids being stripped text).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optcal.exceptions import DataError
from optcal.files.measurements import Measurements, load_measurements, parse_number
from optcal.files.plate import Plate
from optcal.model.robot import Robot

TouchKey = tuple[str, str, int]  # (placement, hole or face_slot(face), touch number)
FACE_MARK = "\x1f"  # whitespace to str.strip: no hole id starts with it


def face_slot(face: str) -> str:
    """The hole slot of a face touch's key."""
    return FACE_MARK + face


def face_of(slot: str) -> str:
    """The face id of a key's hole slot, "" for a hole."""
    return slot[len(FACE_MARK):] if slot.startswith(FACE_MARK) else ""


def slot_label(slot: str) -> str:
    """``hole ID`` or ``face ID`` of a key's hole slot, for people."""
    face = face_of(slot)
    return f"face {face}" if face else f"hole {slot}"


def key_dict(key: TouchKey) -> dict:
    """{placement, hole, touch} of a key; a face touch's: hole "" and its ``plane``."""
    placement, slot, touch = key
    face = face_of(slot)
    if face:
        return {"placement": placement, "hole": "", "plane": face, "touch": touch}
    return {"placement": placement, "hole": slot, "touch": touch}


@dataclass(frozen=True)
class PlannedTouch:
    """One planned touch.

    ``q_file`` are the planned joints in the robot file's units, ``q`` the same in internal
    units (rad, mm); ``axis`` the unit stylus direction (world, towards the tip) and
    ``axis_plate`` the same in the plate frame (None without a plate); ``tilt_deg`` the
    angle between the stylus and the plate's -z axis (None without a plate or column).
    """

    index: int
    placement: str
    hole: str
    touch: int
    q_file: tuple[float, ...]
    q: np.ndarray
    axis: np.ndarray
    axis_plate: np.ndarray | None
    tilt_deg: float | None
    plane: str = ""  # a face touch's face ("" for a hole touch, whose hole is then "")

    @property
    def key(self) -> TouchKey:
        return (self.placement, face_slot(self.plane) if self.plane else self.hole,
                self.touch)

    def label(self) -> str:
        return f"placement {self.placement}, {slot_label(self.key[1])}, touch {self.touch}"

    def step(self) -> str:
        """What the operator does for this touch."""
        return f"rest the probe on face {self.plane}" if self.plane else \
            f"seat the probe in hole {self.hole}"


@dataclass(frozen=True)
class CapturePlan:
    """The planned touches in the plan file's order, and the lookup by key."""

    file: str
    touches: tuple[PlannedTouch, ...]

    def __len__(self) -> int:
        return len(self.touches)

    def find(self, key: TouchKey) -> PlannedTouch | None:
        index = self.__dict__.get("_index")
        if index is None:
            index = {t.key: t for t in self.touches}
            object.__setattr__(self, "_index", index)
        return index.get(key)


def load_capture_plan(path: str | Path, robot: Robot, plate: Plate | None) -> CapturePlan:
    """Read PLAN.csv for capture. Raises DataError naming the file, line and column."""
    meas = load_measurements(path, robot, plate)
    file = str(path)
    if plate is not None:
        for k, name in enumerate(meas.placement):
            if name not in plate.placements:
                raise DataError(file, f"placement '{name}' is not in the plate file",
                                line=int(meas.lines[k]), column="placement")
    plane = meas.plane
    slots = [face_slot(f) if f else str(h) for f, h in zip(plane, meas.hole, strict=True)]
    numbers = _touch_numbers(meas, file, slots)
    axes = _axes(meas, robot)
    q_file = file_values(meas, robot)
    touches = []
    seen: dict[TouchKey, int] = {}
    for k in range(len(meas)):
        key = (str(meas.placement[k]), slots[k], numbers[k])
        if key in seen:
            raise DataError(file, f"touch {key[2]} of {slot_label(key[1])} (placement "
                            f"{key[0]}) is planned twice (also line {seen[key]})",
                            line=int(meas.lines[k]), column="touch")
        seen[key] = int(meas.lines[k])
        axis_plate = tilt = None
        if plate is not None:
            R = plate.placements[key[0]].T_world_plate()[:3, :3]
            axis_plate = R.T @ axes[k]
            inward = -np.asarray(plate.faces[plane[k]].normal) if plane[k] in plate.faces \
                else np.array([0.0, 0.0, -1.0])  # a face's tilt: from its inward normal
            tilt = None if plane[k] and plane[k] not in plate.faces else math.degrees(
                math.acos(float(np.clip(inward @ axis_plate, -1.0, 1.0))))
        touches.append(PlannedTouch(index=k, placement=key[0],
                                    hole="" if plane[k] else key[1], touch=key[2],
                                    q_file=tuple(float(v) for v in q_file[k]),
                                    q=robot.to_internal(q_file[k]), axis=axes[k],
                                    axis_plate=axis_plate, tilt_deg=tilt,
                                    plane=str(plane[k])))
    return CapturePlan(file=file, touches=tuple(touches))


def file_values(meas: Measurements, robot: Robot) -> np.ndarray:
    """The joint values (N, n) in the robot file's units, exactly as the file writes them
    where the cell is a plain number (converting the internal values back can be one unit
    in the last place off), else converted back from the internal values."""
    out = robot.to_file_units(meas.q)
    scale = robot.joint_scale()
    for j, column in enumerate(meas.joint_columns):
        for k, cell in enumerate(meas.table[column].tolist()):
            try:
                value = parse_number(str(cell).strip())
            except ValueError:
                continue
            if value * scale[j] == meas.q[k, j]:
                out[k, j] = value
    return out


def _touch_numbers(meas: Measurements, file: str, slots: list[str]) -> list[int]:
    """The touch column as integers; without it (or blank), 1, 2, ... within each hole (or
    face: ``slots`` the rows' key slots)."""
    counters: dict[tuple[str, str], int] = {}
    out = []
    for k in range(len(meas)):
        key = (str(meas.placement[k]), slots[k])
        counters[key] = counters.get(key, 0) + 1
        value = meas.touch[k]
        if np.isnan(value):
            out.append(counters[key])
        elif float(value).is_integer() and value >= 1:
            out.append(int(value))
        else:
            raise DataError(file, f"touch number {value:g} is not a positive whole number",
                            line=int(meas.lines[k]), column="touch")
    return out


def _axes(meas: Measurements, robot: Robot) -> np.ndarray:
    """Unit stylus directions (N, 3), world, of the nominal robot at the planned joints: what
    the plan's ``axis_x,axis_y,axis_z`` columns hold by the contract, so they are computed
    again rather than parsed."""
    from optcal.model.kinematics import stylus_directions

    return stylus_directions(robot, meas.q)
