"""Scores of robot models on measurements they were not fitted on (``optcal validate``).

Per placement, by the kind of its rows (all lengths mm):
- touches: ``touches``, ``consistency_mm`` (mean over the touches of the distance of a
  touch's sphere centre to the mean of its hole's touches), ``holes`` (that mean per hole)
  and, with a plate, ``spacing_error_mm`` (mean over hole pairs of
  | |m_i - m_j| - |h_i - h_j| |, m the holes' means, h the plate's hole centres);
- plane touches: ``plane_touches``, ``flatness_mm`` (RMS distance of the sphere centres to
  the best plane of their plane id's touches at the placement);
- points: ``points``, ``rms_mm`` and ``max_mm`` of the residuals after the best rigid fit of
  that placement's measured points onto the model's, and where a pose is repeated (the same
  joint values to 1e-6) ISO 9283's pose accuracy ``ap_mm`` (distance of the mean attained
  point, fitted, to the model's point) and repeatability ``rp_mm`` (l_bar + 3 S_l), the
  largest over the repeated poses; on 6D rows ``orientation_rms_deg``, the RMS angle between
  the model's flange orientations and the measured ones turned by the rigid fit's rotation
  and by the best constant target-to-flange rotation.
``overall`` holds the same figures over every row (points: each set-up keeps its own fit).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from optcal.files.io_utils import file_sha256
from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.model.joint_terms import effective_joints
from optcal.model.kinematics import model_for, sphere_positions
from optcal.model.robot import Robot
from optcal.model.transforms import kabsch

POSE_TOLERANCE = 1e-6  # joint values this close (internal units) are the same pose


def score_model(robot: Robot, meas: Measurements, plate: Plate | None = None) -> dict:
    """``{"placements": {NAME: figures}, "overall": figures}`` of ``robot`` on ``meas``."""
    pos = sphere_positions(robot, meas.q)
    flange = None
    if np.any(meas.has_orientation):
        flange = model_for(robot).pose(effective_joints(robot, meas.q),
                                       robot.parameters())[:, :3, :3]
    placements = {}
    touch_parts, point_parts = [], []
    for name, kind, part in _placement_parts(meas, pos, plate, flange):
        if kind == "points":
            point_parts.append(part)
            placements[name] = _point_figures([part])
        else:
            touch_parts.append(part)
            placements[name] = _touch_figures([part])
    overall = {}
    if touch_parts:
        overall |= _touch_figures(touch_parts)
    if point_parts:
        overall |= _point_figures(point_parts)
    return {"placements": placements, "overall": overall}


def residual_maps(robot: Robot, meas: Measurements) -> dict:
    """Per placement, where ``robot`` puts each row and its residual (for the report's 3D
    maps), all mm in the robot's base frame: touches ``{"kind": "touches", "xyz": (n, 3)
    sphere centres, "residual": (n,) distances to their hole's mean, "hole": (n,) hole ids,
    "means": {HOLE: (3,)}, "plane_xyz": (m, 3), "plane_residual": (m,) distances to their
    best plane}``; points ``{"kind": "points", "xyz": (n, 3) the model's points,
    "residual": (n,) after the set-up's best rigid fit}``."""
    pos = sphere_positions(robot, meas.q)
    out = {}
    for name, kind, part in _placement_parts(meas, pos, None, None):
        if kind == "points":
            out[name] = {"kind": kind, "xyz": pos[part["rows"]], "residual": part["residual"]}
            continue
        touched, planar = part["rows"], part["plane_rows"]
        out[name] = {"kind": kind, "xyz": pos[touched], "residual": part["distances"],
                     "hole": meas.hole[touched], "means": part["means"],
                     "plane_xyz": pos[planar],
                     "plane_residual": (np.abs(part["flatness"]) if part["flatness"] is not None
                                        else np.zeros(0))}
    return out


def _placement_parts(meas: Measurements, pos: np.ndarray, plate: Plate | None,
                     flange: np.ndarray | None):
    """(placement, "points" or "touches", its parts) for every placement, in file order."""
    for name in meas.placements():
        rows = np.flatnonzero(meas.placement == name)
        if meas.is_point[rows].all():
            yield name, "points", _point_parts(meas, pos, rows, flange)
        else:
            yield name, "touches", _touch_parts(meas, pos, rows, plate, name)


# --------------------------------------------------------------------- touches
def _touch_parts(meas: Measurements, pos: np.ndarray, rows: np.ndarray,
                 plate: Plate | None, name: str) -> dict:
    """A placement's distances to their hole's mean, per-hole means and spacing errors, and
    its plane touches' distances to their best planes."""
    is_plane = np.asarray(meas.is_plane, dtype=bool)
    flat, plane_rows = [], [np.zeros(0, dtype=int)]
    for plane in dict.fromkeys(meas.plane[rows[is_plane[rows]]].tolist()):
        idx = rows[meas.plane[rows] == plane]
        flat.append(plane_distances(pos[idx]))
        plane_rows.append(idx)
    rows = rows[~is_plane[rows]]
    holes = list(dict.fromkeys(meas.hole[rows].tolist()))
    distances, per_hole, means, order = [np.zeros(0)], {}, {}, [np.zeros(0, dtype=int)]
    for hole in holes:
        idx = rows[meas.hole[rows] == hole]
        mean = pos[idx].mean(axis=0)
        d = np.linalg.norm(pos[idx] - mean, axis=1)
        distances.append(d)
        order.append(idx)
        per_hole[hole] = float(d.mean())
        means[hole] = mean
    spacing = None
    if plate is not None:
        known = [h for h in holes if h in plate.holes]
        spacing = [abs(float(np.linalg.norm(means[a] - means[b]))
                       - float(np.linalg.norm(np.subtract(plate.holes[a], plate.holes[b]))))
                   for i, a in enumerate(known) for b in known[i + 1:]]
    return {"distances": np.concatenate(distances), "holes": per_hole, "spacing": spacing,
            "name": name, "flatness": np.concatenate(flat) if flat else None,
            "rows": np.concatenate(order), "means": means,
            "plane_rows": np.concatenate(plane_rows)}


def plane_distances(points: np.ndarray) -> np.ndarray:
    """Signed distances (k,) mm of points (k, 3) to their least-squares plane (zeros for
    fewer than 4, which any plane fits)."""
    points = np.asarray(points, dtype=float)
    if len(points) < 4:
        return np.zeros(len(points))
    centred = points - points.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    return centred @ normal


def _touch_figures(parts: list[dict]) -> dict:
    d = np.concatenate([p["distances"] for p in parts])
    out = {}
    if d.size:
        out = {"touches": int(d.size), "consistency_mm": float(d.mean())}
        spacing = [e for p in parts if p["spacing"] is not None for e in p["spacing"]]
        if any(p["spacing"] is not None for p in parts):
            out["spacing_error_mm"] = float(np.mean(spacing)) if spacing else None
        if len(parts) == 1:
            out["holes"] = parts[0]["holes"]
    flat = [p["flatness"] for p in parts if p["flatness"] is not None]
    if flat:
        f = np.concatenate(flat)
        out |= {"plane_touches": int(f.size), "flatness_mm": float(np.sqrt(np.mean(f ** 2)))}
    return out


# --------------------------------------------------------------------- points
def _point_parts(meas: Measurements, pos: np.ndarray, rows: np.ndarray,
                 flange: np.ndarray | None = None) -> dict:
    """A set-up's residuals after its rigid fit, its orientation errors (deg, rows with
    one; ``flange`` (N, 3, 3) the model's flange rotations) and its repeated poses' AP and
    RP."""
    measured, model = meas.point[rows], pos[rows]
    R, t = kabsch(measured, model)
    angles = np.zeros(0)
    oriented = rows[meas.has_orientation[rows]]
    if flange is not None and oriented.size:
        from optcal.observations.instrument_poses import project_rotation, rotation_residual_deg

        turned = R @ meas.rotation[oriented]  # R_world_target up to the target rotation
        B = project_rotation(np.einsum("nji,njk->ik", turned, flange[oriented]))
        angles = rotation_residual_deg(turned @ B, flange[oriented])
    fitted = measured @ R.T + t
    residual = np.linalg.norm(fitted - model, axis=1)
    ap, rp = [], []
    for group in repeated_poses(meas.q[rows]):
        cluster = fitted[group]
        centre = cluster.mean(axis=0)
        ap.append(float(np.linalg.norm(centre - model[group].mean(axis=0))))
        rp.append(iso_repeatability(cluster))
    return {"residual": residual, "ap": ap, "rp": rp, "angles": angles, "rows": rows}


def _point_figures(parts: list[dict]) -> dict:
    r = np.concatenate([p["residual"] for p in parts])
    out = {"points": int(r.size), "rms_mm": float(np.sqrt(np.mean(r ** 2))),
           "max_mm": float(r.max())}
    angles = np.concatenate([p.get("angles", np.zeros(0)) for p in parts])
    if angles.size:
        out["orientation_rms_deg"] = float(np.sqrt(np.mean(angles ** 2)))
    ap = [a for p in parts for a in p["ap"]]
    if ap:
        out |= {"repeated_poses": len(ap), "ap_mm": max(ap),
                "rp_mm": max(x for p in parts for x in p["rp"])}
    return out


def repeated_poses(q: np.ndarray) -> list[np.ndarray]:
    """Row indices of each pose visited more than once (joint values equal to
    ``POSE_TOLERANCE``), in order of first visit."""
    keys = np.round(np.asarray(q, dtype=float) / POSE_TOLERANCE).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    groups = [np.flatnonzero(inverse == k) for k in np.argsort(first)]
    return [g for g in groups if g.size > 1]


def iso_repeatability(cluster: np.ndarray) -> float:
    """ISO 9283 pose repeatability of attained points (n, 3) mm: l_bar + 3 S_l, l the
    distances to their mean and S_l their sample standard deviation."""
    dist = np.linalg.norm(cluster - cluster.mean(axis=0), axis=1)
    spread = float(np.std(dist, ddof=1)) if dist.size > 1 else 0.0
    return float(dist.mean()) + 3.0 * spread


# --------------------------------------------------------------------- tables
# (key, label) of the figures the tables show, in order
ROWS = (("touches", "touches"), ("consistency_mm", "consistency mm"),
        ("spacing_error_mm", "spacing error mm"), ("plane_touches", "plane touches"),
        ("flatness_mm", "flatness mm"), ("points", "points"),
        ("rms_mm", "RMS mm"), ("max_mm", "max mm"), ("orientation_rms_deg", "orientation RMS deg"),
        ("ap_mm", "AP mm"), ("rp_mm", "RP mm"))


def table_rows(doc: dict) -> list[tuple[str, str, list]]:
    """(placement, figure label, one value per model) for every figure some model has."""
    models = doc["models"]
    names = list(models[0]["placements"]) + ["overall"]
    out = []
    for name in names:
        figs = [m["overall"] if name == "overall" else m["placements"][name] for m in models]
        for key, label in ROWS:
            if any(key in f for f in figs):
                out.append((name, label, [f.get(key) for f in figs]))
    return out



# --------------------------------------------------------------------- checks
def headline(figures: dict) -> float | None:
    """The acceptance figure of a placement: consistency (touches), RMS (points) or, for
    plane touches only, flatness, mm."""
    value = figures.get("consistency_mm", figures.get("rms_mm", figures.get("flatness_mm")))
    return None if value is None else float(value)


def failing_placements(scores: dict, max_error: float) -> list[str]:
    """The placements whose acceptance figure exceeds ``max_error`` mm."""
    return [name for name, fig in scores["placements"].items()
            if (headline(fig) or 0.0) > max_error]


def fitted_on(robot: Robot, data_file: str | Path) -> bool:
    """Whether ``robot``'s calibration section says it was fitted on ``data_file`` (the same
    SHA-256 where it holds one, else the same file name)."""
    cal = robot.calibration or {}
    digest = cal.get("dataset_sha256")
    if digest:
        return digest == file_sha256(data_file)
    dataset = cal.get("dataset")
    return bool(dataset) and Path(str(dataset)).name == Path(data_file).name
