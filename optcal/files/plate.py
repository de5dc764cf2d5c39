"""The calibration plate: hole pattern, probe geometry, placements (plate YAML).

Plate files are always in mm and degrees. The plate's +z axis points out of the surface,
towards the probe. A seated sphere's centre is at ``hole + [0, 0, sqrt(R^2 - r^2)]`` in the
plate frame (R sphere radius, r hole radius). Inside optcal angles are in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from optcal.exceptions import DataError
from optcal.files.io_utils import (
    atomic_write_text,
    check_keys,
    dump_yaml,
    exact_angle,
    load_yaml_mapping,
    mapping_value,
    number_value,
    vector_value,
)
from optcal.model.transforms import pose_matrix


def hole_id(value) -> str:
    """Hole ids compare as text; a number with an integer value is written without decimals."""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if math.isfinite(value) and float(value).is_integer():
            return str(int(value))
        return repr(float(value))
    text = str(value).strip()
    try:
        number = float(text)
    except ValueError:
        return text
    if math.isfinite(number) and number.is_integer() and text.lower() not in ("inf", "nan"):
        return str(int(number))
    return text


@dataclass(frozen=True)
class Placement:
    """Where the plate is fixed: T_world_plate from xyz (mm) and rpy (rad)."""

    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]

    def T_world_plate(self) -> np.ndarray:
        return pose_matrix(self.xyz, self.rpy)


@dataclass(frozen=True)
class Face:
    """A flat face of the plate (or of what it is fixed to), in the plate frame: a point on
    it (mm) and its unit outward normal, on the side the probe comes from."""

    name: str
    point: tuple[float, float, float]
    normal: tuple[float, float, float]

    def sphere_plane_plate(self, sphere_radius: float) -> tuple[np.ndarray, float]:
        """The plane of a resting sphere's centre in the plate frame: unit normal n and
        offset d (mm) with n . c = d for every centre c."""
        n = np.asarray(self.normal, dtype=float)
        return n, float(n @ np.asarray(self.point, dtype=float)) + sphere_radius


@dataclass(frozen=True)
class Plate:
    """Hole centres (plate frame, mm), probe geometry, placements and optional faces."""

    name: str
    holes: dict[str, tuple[float, float, float]]
    sphere_diameter: float  # mm
    hole_diameter: float  # mm
    max_tilt: float  # rad
    placements: dict[str, Placement]
    faces: dict[str, Face] = field(default_factory=dict)

    @property
    def sphere_radius(self) -> float:
        """mm."""
        return self.sphere_diameter / 2.0

    def face_plane_world(self, face: str, placement: str) -> tuple[np.ndarray, float]:
        """The plane of a resting sphere's centre on ``face`` at ``placement`` in the world:
        unit normal n and offset d (mm), n . c = d."""
        n, d = self.faces[face].sphere_plane_plate(self.sphere_radius)
        T = self.placements[placement].T_world_plate()
        n_w = T[:3, :3] @ n
        return n_w, float(d + n_w @ T[:3, 3])

    @property
    def hole_ids(self) -> tuple[str, ...]:
        return tuple(self.holes)

    @property
    def seat_height(self) -> float:
        """Height of a seated sphere's centre above the hole centre, mm."""
        R, r = self.sphere_diameter / 2.0, self.hole_diameter / 2.0
        return math.sqrt(R * R - r * r)

    def seated_points_plate(self) -> np.ndarray:
        """Seated sphere centres in the plate frame, (H, 3) mm, in ``hole_ids`` order."""
        pts = np.array([self.holes[h] for h in self.hole_ids], dtype=float)
        return pts + np.array([0.0, 0.0, self.seat_height])

    def seated_points_world(self, placement: str) -> np.ndarray:
        """Seated sphere centres in the world for one placement, (H, 3) mm."""
        T = self.placements[placement].T_world_plate()
        return self.seated_points_plate() @ T[:3, :3].T + T[:3, 3]

    def adjacent_pairs(self) -> list[tuple[str, str]]:
        """Neighbouring holes along a plate axis with no hole between them."""
        cached = self.__dict__.get("_adjacent_pairs")  # the plate is immutable: compute once
        if cached is None:
            cached = self._find_adjacent_pairs()
            object.__setattr__(self, "_adjacent_pairs", cached)
        return list(cached)

    def _find_adjacent_pairs(self) -> list[tuple[str, str]]:
        """Per plate axis (x, y): the holes on each line along it (the other two coordinates
        equal to 1e-6 mm) sorted along it, each next to the following one: O(n log n)."""
        ids = self.hole_ids
        pts = np.array([self.holes[h] for h in ids], dtype=float).reshape(-1, 3)
        found = set()
        for axis in range(2):
            other = [k for k in range(3) if k != axis]
            lines: dict[tuple[float, ...], list[int]] = {}
            for k, key in enumerate(map(tuple, np.round(pts[:, other], 6).tolist())):
                lines.setdefault(key, []).append(k)
            for members in lines.values():
                members.sort(key=lambda k: pts[k, axis])
                for a, b in zip(members[:-1], members[1:], strict=True):
                    if pts[b, axis] - pts[a, axis] > 1e-9:
                        found.add((min(a, b), max(a, b)))
        return [(ids[i], ids[j]) for i, j in sorted(found)]


# every key a plate file may hold, per mapping (any other is an error naming the closest)
FILE_KEYS = ("name", "holes", "probe", "placements", "faces")
PROBE_KEYS = ("sphere_diameter", "hole_diameter", "max_tilt")
PLACEMENT_KEYS = ("xyz", "rpy")
FACE_KEYS = ("point", "normal")


def plate_from_dict(doc: dict, file: str = "<plate>") -> Plate:
    """Build a Plate from the parsed plate YAML; DataError naming the key otherwise."""
    check_keys(file, "", doc, FILE_KEYS)
    holes = _holes(file, doc.get("holes"))
    probe = _probe(file, doc.get("probe"))
    placements = _placements(file, doc.get("placements"))
    faces = _faces(file, doc["faces"]) if doc.get("faces") is not None else {}
    return Plate(name=str(doc.get("name", Path(file).stem)), holes=holes, **probe,
                 placements=placements, faces=faces)


def _holes(file: str, doc) -> dict[str, tuple[float, float, float]]:
    doc = mapping_value(file, "holes", doc, what="a non-empty mapping of hole id to [x, y, z]",
                        non_empty=True)
    holes: dict[str, tuple[float, float, float]] = {}
    for key, value in doc.items():
        hid = hole_id(key)
        if hid in holes:
            raise DataError(file, f"duplicated hole id '{hid}'", key=f"holes.{hid}")
        holes[hid] = vector_value(file, f"holes.{hid}", value)
    return holes


def _probe(file: str, doc) -> dict[str, float]:
    """The probe's Plate fields: diameters (mm) and ``max_tilt`` (rad), checked against the
    seated-centre rule."""
    doc = mapping_value(file, "probe", doc, PROBE_KEYS)
    values = {}
    for key in PROBE_KEYS:
        if key not in doc:
            raise DataError(file, "missing required key", key=f"probe.{key}")
        values[key] = number_value(file, f"probe.{key}", doc[key])
    R, r = values["sphere_diameter"] / 2.0, values["hole_diameter"] / 2.0
    if R <= 0:
        raise DataError(file, "must be positive", key="probe.sphere_diameter")
    if not 0 < r < R:
        raise DataError(file, "must be positive and smaller than the sphere diameter",
                        key="probe.hole_diameter")
    tilt_max = 90.0 - math.degrees(math.asin(r / R))
    if not 0 <= values["max_tilt"] <= tilt_max:
        raise DataError(file, f"{values['max_tilt']} deg is above {tilt_max:.1f} deg, where the "
                        "stylus would touch the hole's edge (90 - asin(r/R))",
                        key="probe.max_tilt")
    return dict(values, max_tilt=math.radians(values["max_tilt"]))


def _placements(file: str, doc) -> dict[str, Placement]:
    doc = mapping_value(file, "placements", doc, what="a non-empty mapping of name to "
                        "{xyz, rpy}", non_empty=True)
    placements = {}
    for key, value in doc.items():
        name = str(key)
        where = f"placements.{name}"
        value = mapping_value(file, where, value, PLACEMENT_KEYS,
                              what="a mapping with xyz and rpy")
        if "xyz" not in value:
            raise DataError(file, "missing required key", key=f"{where}.xyz")
        xyz = vector_value(file, f"{where}.xyz", value["xyz"])
        rpy = tuple(math.radians(v) for v in vector_value(file, f"{where}.rpy",
                                                      value.get("rpy", [0, 0, 0])))
        placements[name] = Placement(name, xyz, rpy)
    return placements


def _faces(file: str, doc) -> dict[str, Face]:
    """``faces:``: id -> {point: [x, y, z] mm, normal: [x, y, z]}, normals made unit."""
    doc = mapping_value(file, "faces", doc, what="a mapping of face id to {point, normal}")
    faces: dict[str, Face] = {}
    for key, value in doc.items():
        fid = hole_id(key)
        where = f"faces.{fid}"
        if fid in faces:
            raise DataError(file, f"duplicated face id '{fid}'", key=where)
        value = mapping_value(file, where, value, FACE_KEYS, what="a mapping with point and normal")
        for k in FACE_KEYS:
            if k not in value:
                raise DataError(file, "missing required key", key=f"{where}.{k}")
        point = vector_value(file, f"{where}.point", value["point"])
        normal = np.array(vector_value(file, f"{where}.normal", value["normal"]))
        length = float(np.linalg.norm(normal))
        if not length > 1e-9:
            raise DataError(file, "must not be the zero vector", key=f"{where}.normal")
        faces[fid] = Face(fid, point, tuple(float(v) for v in normal / length))
    return faces


def load_plate(path: str | Path) -> Plate:
    """Read a plate YAML file. Raises DataError naming the file and the key on bad input."""
    return plate_from_dict(load_yaml_mapping(path, "plate"), file=str(path))


def plate_to_dict(plate: Plate) -> dict:
    """The plate YAML document (mm, deg), every number exact on reading back."""
    def deg(v: float) -> float:
        return exact_angle(v, "deg")

    return {
        "name": plate.name,
        "holes": {h: [float(v) for v in xyz] for h, xyz in plate.holes.items()},
        "probe": {"sphere_diameter": float(plate.sphere_diameter),
                  "hole_diameter": float(plate.hole_diameter),
                  "max_tilt": deg(plate.max_tilt)},
        "placements": {name: {"xyz": [float(v) for v in pl.xyz],
                              "rpy": [deg(v) for v in pl.rpy]}
                       for name, pl in plate.placements.items()},
        **({"faces": {f: {"point": [float(v) for v in face.point],
                          "normal": [float(v) for v in face.normal]}
                      for f, face in plate.faces.items()}} if plate.faces else {}),
    }


def plate_to_yaml(plate: Plate) -> str:
    """YAML text of the plate; floats written with repr so that they round-trip."""
    return dump_yaml(plate_to_dict(plate))


def save_plate(plate: Plate, path: str | Path) -> None:
    """Write the plate YAML atomically (nothing partial on failure)."""
    atomic_write_text(path, plate_to_yaml(plate))
