"""A plan's result: the chosen touches, the plan file, the plan document and its table."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from optcal import __version__
from optcal.files.io_utils import atomic_write_text
from optcal.files.plate import Plate
from optcal.model.robot import Robot
from optcal.reports.plan import INDEX_LABELS
from planning.candidates import CandidateSet
from planning.criteria import Criterion
from planning.design import DesignResult
from planning.faces import FaceCandidates
from planning.information import Calibration
from planning.region import Region
from planning.shopfloor import ShopFloor

# the plan's figures (their names and meanings: optcal.reports.plan.INDEX_LABELS); the
# *_region_mm ones only with a region (without one they are the workspace's)
INDEX_KEYS = ("pred_std_mm", "pred_std_planned_mm", "pred_median_mm", "pred_std_design_mm",
              "O1", "O2", "O3", "O4", "O5", "log_det",
              "plate_pattern_workspace_mm", "plate_pattern_plate_mm",
              "hole_points_workspace_mm", "hole_points_plate_mm")
REGION_KEYS = ("plate_pattern_region_mm", "hole_points_region_mm")


def index_keys(indices: dict) -> tuple[str, ...]:
    """The keys of ``indices`` in table order: ``INDEX_KEYS``, then the region's."""
    return tuple(k for k in (*INDEX_KEYS, *REGION_KEYS) if k in indices)


def index_stats(values: list[dict]) -> dict:
    """count, median, best and worst (by the headline predicted error) of index dicts."""
    order = np.argsort([v["pred_std_mm"] for v in values])
    median = {k: float(np.median([v[k] for v in values])) for k in index_keys(values[0])}
    return {"count": len(values), "median": median, "best": values[order[0]],
            "worst": values[order[-1]]}


@dataclass(frozen=True)
class PlanResult:
    """The chosen touches (internal joint values) and every figure of the plan.

    ``indices`` the plan's (``INDEX_KEYS``); ``random_indices`` and ``operator_indices``
    (``index_stats``) those of random plans on every arm branch and of an operator's hand
    (``planning.baselines``); ``error_map`` the predicted error at the region's points;
    ``placement_design`` the choice of the plate placements (``planning.placements``) when
    the planner made it, else None. With faces, ``face_selection`` indexes the chosen
    ``face_candidates`` and ``selection`` holds the hole touches left (``faces`` the
    comparison); ``indices`` and the baselines are those of the hole plan of K per hole.
    """

    robot: Robot
    plate: Plate
    candidates: CandidateSet
    selection: np.ndarray  # candidate indices, K per hole, hole order
    criterion: Criterion
    touches_per_hole: int
    seed: int | None
    free_names: tuple[str, ...]
    indices: dict
    random_indices: dict
    design: DesignResult
    noise_mm: float
    timing_s: dict
    robot_file: str | None = None
    plate_file: str | None = None
    branches: dict = field(default_factory=dict)
    calibration: Calibration = Calibration.PLATE_PATTERN
    joint_noise_deg: float = 0.0
    operator_indices: dict = field(default_factory=dict)
    shop: ShopFloor = field(default_factory=ShopFloor)
    region: Region | None = None
    error_map: dict = field(default_factory=dict)
    placement_design: dict | None = None
    approach_replaced: int = 0
    cover: dict | None = None  # where data already measured reach (``cover_candidates``)
    warnings: tuple[str, ...] = ()  # what the planning warned about, one line each
    face_candidates: FaceCandidates | None = None  # with faces (``planning.faces``)
    face_selection: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    faces: dict | None = None  # what the face touches buy (``planning.faces.faces_summary``)
    created: str = field(default_factory=lambda: datetime.now(UTC).strftime(
        "%Y-%m-%dT%H:%M:%SZ"))

    @property
    def q(self) -> np.ndarray:
        """Planned joint values (N, n), internal units, in plan order."""
        return self.candidates.q[self.selection]

    def plan_dict(self) -> dict[tuple[str, str], np.ndarray]:
        """{(placement, hole): (K, n) joint values} as ``simulate_touches(plan=...)`` takes."""
        return touches_by_hole(self.candidates, self.selection)

    def frame(self) -> pd.DataFrame:
        """The plan table: placement, hole, touch, joints (robot units), tilt_deg, axis_*,
        branch; with faces also ``plane`` (face rows: hole empty, the face id) and the face's
        world normal ``normal_x, normal_y, normal_z`` (empty on hole rows), each placement's
        face rows after its hole rows."""
        c, sel = self.candidates, self.selection
        rows = {"placement": list(c.placement[sel]), "hole": list(c.hole[sel]),
                "plane": [""] * len(sel), "q": c.q[sel], "tilt": c.tilt[sel],
                "axis": c.direction[sel], "branch": list(c.branch[sel])}
        f, fs = self.face_candidates, self.face_selection
        if f is not None:
            rows = {"placement": rows["placement"] + list(f.placement[fs]),
                    "hole": rows["hole"] + [""] * len(fs),
                    "plane": rows["plane"] + list(f.face[fs]),
                    "q": np.concatenate([rows["q"], f.q[fs]]),
                    "tilt": np.concatenate([rows["tilt"], f.tilt[fs]]),
                    "axis": np.concatenate([rows["axis"], f.direction[fs]]),
                    "branch": rows["branch"] + list(f.branch[fs]),
                    "normal": np.concatenate([np.full((len(sel), 3), np.nan), f.normal[fs]])}
            rank = {p: k for k, p in enumerate(dict.fromkeys(rows["placement"]))}
            order = sorted(range(len(rows["hole"])), key=lambda k: (
                rank[rows["placement"][k]], rows["plane"][k] != ""))
            rows = {k: (v[order] if isinstance(v, np.ndarray) else [v[i] for i in order])
                    for k, v in rows.items()}
        touch = np.zeros(len(rows["hole"]), dtype=int)
        count: dict[tuple, int] = {}
        for k, key in enumerate(zip(rows["placement"], rows["hole"], rows["plane"],
                                    strict=True)):
            count[key] = count.get(key, 0) + 1
            touch[k] = count[key]
        q_file = self.robot.to_file_units(rows["q"])
        data: dict[str, object] = {"placement": rows["placement"], "hole": rows["hole"]}
        if f is not None:
            data["plane"] = rows["plane"]
        data["touch"] = touch
        for j, name in enumerate(self.robot.joint_names):
            data[name] = q_file[:, j]
        data["tilt_deg"] = np.degrees(rows["tilt"])
        for k, axis in enumerate("xyz"):
            data[f"axis_{axis}"] = rows["axis"][:, k]
        data["branch"] = rows["branch"]
        if f is not None:  # face rows: the face's world normal (the program's approach)
            for k, axis in enumerate("xyz"):
                data[f"normal_{axis}"] = rows["normal"][:, k]
        return pd.DataFrame(data)

    def csv_text(self) -> str:
        """The plan file's text (exact floats), readable by ``optcal simulate --plan``."""
        return self.frame().to_csv(index=False, lineterminator="\n")

    def write_csv(self, path: str | Path) -> None:
        """The plan file, written atomically."""
        atomic_write_text(path, self.csv_text())

    def to_dict(self) -> dict:
        """The plan document (what ``optcal plan --json`` writes and the plan report reads)."""
        c, sel = self.candidates, self.selection
        frame = self.frame()
        units = ["deg" if (j.is_revolute and self.robot.angle_unit == "deg") else
                 ("rad" if j.is_revolute else "mm") for j in self.robot.joints]
        touches = []
        holes = frame if "plane" not in frame else \
            frame[frame["plane"] == ""].reset_index(drop=True)
        for k, i in enumerate(sel):
            touches.append({"placement": str(holes["placement"][k]),
                            "hole": str(holes["hole"][k]), "touch": int(holes["touch"][k]),
                            "q": [float(v) for v in self.robot.to_file_units(c.q[i])],
                            "tilt_deg": float(np.degrees(c.tilt[i])),
                            "axis": [float(v) for v in c.direction[i]],
                            "sphere": [float(v) for v in c.sphere[i]],
                            "branch": str(c.branch[i])})
        touches += self.face_touches(frame)
        relaxation = self.design.to_dict()
        relaxation["candidates"] = len(c)
        return {"optcal_version": __version__, "created": self.created,
                "robot": {"name": self.robot.name, "file": self.robot_file},
                "plate": {"name": self.plate.name, "file": self.plate_file,
                          "placements": {name: {"xyz": list(pl.xyz),
                                                "rpy_deg": list(np.degrees(pl.rpy))}
                                         for name, pl in self.plate.placements.items()}},
                "criterion": self.criterion.value, "touches_per_hole": self.touches_per_hole,
                "candidates_per_hole": int(np.bincount(c.group[c.is_uniform]).max()),
                "extra_candidates_per_hole": int((~c.is_uniform).sum() // len(c.groups)),
                "seed": self.seed,
                "joint_names": list(self.robot.joint_names), "joint_units": units,
                "identified_parameters": list(self.free_names),
                "touches": touches,
                "indices": {"plan": self.indices, "random": self.random_indices,
                            "operator": self.operator_indices},
                "relaxation": relaxation,
                "branches": self.branches,
                "design_calibration": self.calibration.value,
                "joint_noise_deg": self.joint_noise_deg,
                "shop_floor": self.shop.to_dict(),
                "approach_replaced": self.approach_replaced,
                "region": None if self.region is None else self.region.to_dict(),
                "error_map": self.error_map,
                "placements": self.placement_design,
                "cover": self.cover,
                "warnings": list(self.warnings),
                "faces": self.faces,
                "noise_mm": self.noise_mm, "timing_s": self.timing_s}

    def face_touches(self, frame: pd.DataFrame) -> list[dict]:
        """The plan document's face touches (``plane`` their face, ``hole`` empty,
        ``sphere`` the contact on the face's sphere plane, ``normal`` the face's)."""
        f, fs = self.face_candidates, self.face_selection
        if f is None:
            return []
        faces = frame[frame["plane"] != ""].reset_index(drop=True)  # in face_selection order
        out = []
        for k, i in enumerate(fs):
            out.append({"placement": str(f.placement[i]), "hole": "", "plane": str(f.face[i]),
                        "touch": int(faces["touch"][k]),
                        "q": [float(v) for v in self.robot.to_file_units(f.q[i])],
                        "tilt_deg": float(np.degrees(f.tilt[i])),
                        "axis": [float(v) for v in f.direction[i]],
                        "sphere": [float(v) for v in f.contact[i]],
                        "normal": [float(v) for v in f.normal[i]],
                        "branch": str(f.branch[i])})
        return out

    def faces_line(self) -> str:
        """What the face touches buy, in one line (empty without faces)."""
        f = self.faces
        if not f:
            return ""
        where = "; ".join(f"{p}: " + ", ".join(f"{k} {n}" for k, n in v.items())
                          for p, v in f["per_face"].items()) or "none chosen"
        text = (f"faces ({', '.join(f['faces'])}): {f['face_touches']} of the {f['touches']} "
                f"touches rest on a face ({where}); ")
        if "holes_only_mm" in f:
            return text + (f"predicted error {f['holes_only_mm']:.4g} mm with holes only, "
                           f"{f['with_faces_mm']:.4g} mm with holes and faces at the same "
                           "touch count (the figures above: the hole plan)")
        return text + (f"{f['criterion']} {f['holes_only']:.6g} with holes only, "
                       f"{f['with_faces']:.6g} with holes and faces")

    def table(self) -> str:
        """The plan's indices next to the random plans' and an operator's (medians)."""
        r, o = self.random_indices, self.operator_indices
        lines = [f"{'figure':<38}{'plan':>11}{'operator':>11}{'random median':>15}"
                 f"{'best':>11}{'worst':>11}"]
        for key in index_keys(self.indices):
            op = o["median"][key] if o else float("nan")
            name, _, unit = INDEX_LABELS[key]
            label = f"{name} ({unit})" if unit == "mm" else name
            lines.append(f"{label:<38}{self.indices[key]:>11.5g}{op:>11.5g}"
                         f"{r['median'][key]:>15.5g}{r['best'][key]:>11.5g}"
                         f"{r['worst'][key]:>11.5g}")
        b = self.branches
        if b:
            lines.append(f"arm branches: the plan uses {b['plan_branches']} (per hole up to "
                         f"{b['plan_branches_per_hole_max']}); keeping each hole on its most "
                         f"common branch: {self.criterion.value} {b['single_branch_value']:.6g}"
                         f" vs {b['mixed_value']:.6g}, predicted error "
                         f"{b['single_branch_pred_std_mm']:.4g} mm vs "
                         f"{self.indices['pred_std_mm']:.4g} mm")
        lines.append(self.design_line())
        if self.faces:
            lines.append(self.faces_line())
        pd_ = self.placement_design
        if pd_:
            lines.append(f"placements: {pd_['count']} chosen of {pd_['candidates']} candidate "
                         f"placements ({pd_['admissible']} admissible) in the region; "
                         f"their design's gap to the bound over every candidate placement "
                         f"and touch {pd_['error_gap']:.2%} of its criterion as an error")
        return "\n".join(lines)

    def design_line(self) -> str:
        """The relaxation's figures in one line."""
        d = self.design
        n_all = len(self.candidates)
        if d.status == "frank-wolfe":
            text = (f"relaxation ({d.criterion.value}) over all {n_all} candidates by "
                    f"{d.fw_steps} Frank-Wolfe steps: bound {d.bound_all:.6g}")
        else:
            text = (f"relaxation ({d.criterion.value}) over {d.screened} of the {n_all} "
                    f"candidates (cvxpy: {d.status}): bound {d.bound:.6g}; bound over all "
                    f"{n_all} candidates {d.bound_all:.6g} (from {d.bound_linear:.6g}, "
                    f"{d.fw_steps} Frank-Wolfe steps)")
        text += (f"; plan: rounded {d.rounded:.6g}, exchanged {d.exchanged:.6g} "
                 f"({d.exchange.swaps} swaps), gap to the all-candidate bound {d.gap:.4g}"
                 + (" (log det)" if d.criterion is Criterion.D else " (relative)"))
        if d.criterion is Criterion.I:
            text += f", {d.error_gap:.2%} of the design criterion as an error"
        return text


def touches_by_hole(candidates: CandidateSet, selection: np.ndarray
                    ) -> dict[tuple[str, str], np.ndarray]:
    """{(placement, hole): (K, n) joint values} of a selection of candidates."""
    out: dict[tuple[str, str], list] = {}
    for i in selection:
        out.setdefault(candidates.groups[candidates.group[i]], []).append(candidates.q[i])
    return {k: np.array(v) for k, v in out.items()}
