"""Face touches in a plan: where on the plate's declared faces to rest the probe, and how
many of a placement's touches to spend there.

A face touch puts the sphere centre ``c`` on the face's plane offset by the sphere radius:
``n . c = d`` with ``n``, ``d`` the plane of the face moved by the plate's pose (the radius
fixes the offset, so the face adds no unknown). Its residual ``r = n . p(q, theta) - d(pose)``
gives one information row: ``n^T J`` for the kinematic parameters (``J`` the sphere-centre
Jacobian the hole touches use) and ``n^T [I3, -skew(y - c_g)]`` for the placement's pose
(``y`` the contact's sphere centre, ``c_g`` the centroid the placement's hole touches are
eliminated about), so that a face touch joins its placement's elimination group. The row is
kept as the first of three (the other two zero) and whitened by its normal's share of the
seating and joint reading noise, so that face and hole touches add up in one
``GroupBlocks``.

Candidates: a grid of points per face over the hole pattern's extent projected onto the
face, each reached at stylus directions in the tilt cone about the face's inward normal
(``generate_candidates`` on a stand-in plate whose holes are those points, seated at the
face's sphere plane, placed at the face's frame).

The design: the hole plan (K per hole) first; then an exchange over the hole touches and
the face candidates of each placement at the same number of touches: a hole touch may be
swapped for another candidate of its hole or for a face touch, a face touch for another face
candidate or back to a hole that lost one; every hole keeps a touch. Every swap improves the
criterion, so the plan with faces never predicts worse than the hole plan it starts from.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from optcal.exceptions import PlanningError
from optcal.files.plate import Face, Placement, Plate
from optcal.model.kinematics import model_for
from optcal.model.transforms import rotation_to_rpy, skew
from optcal.programs.touches import approach_configurations
from planning.candidates import CandidateOptions, CandidateSet, generate_candidates
from planning.criteria import Criterion, criterion_value, score
from planning.design import SwapState, scores_woodbury, whiten
from planning.information import GroupBlocks, InformationModel, scaled_jacobians
from planning.information import touch_observation as _touch_observation

FACE_GRID = 3  # candidate points per in-plane axis of a face
MIN_SPAN_MM = 10.0  # a face axis along which the holes span less: the face's point +- 5 mm
FACE_SWEEPS = 10  # sweeps of the mixed exchange


# --------------------------------------------------------------------- geometry
def face_frame(face: Face) -> np.ndarray:
    """T_plate_face (4, 4): origin the face's point, z its normal, x the plate's x (or y)
    axis made perpendicular to it."""
    n = np.asarray(face.normal, dtype=float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ n) * n
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    T[:3, 3] = face.point
    return T


def face_points(plate: Plate, face: Face, grid: int = FACE_GRID) -> np.ndarray:
    """Candidate contact points (k, 2) in the face frame's x, y (mm): a ``grid`` x ``grid``
    grid over the hole centres' extent projected onto the face (an axis where that extent
    is under ``MIN_SPAN_MM``: the face's point +- 5 mm)."""
    T = face_frame(face)
    holes = np.array(list(plate.holes.values()), dtype=float)
    local = (holes - T[:3, 3]) @ T[:3, :3]
    axes = []
    for k in range(2):
        lo, hi = local[:, k].min(), local[:, k].max()
        if hi - lo < MIN_SPAN_MM:
            lo, hi = -MIN_SPAN_MM / 2.0, MIN_SPAN_MM / 2.0
        axes.append(np.linspace(lo, hi, grid))
    u, v = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([u.ravel(), v.ravel()])


def face_key(placement: str, face: str) -> str:
    """The stand-in plate's placement name of a face at a placement."""
    return f"{placement}\x1f{face}"


def face_plate(plate: Plate, face: str, grid: int = FACE_GRID) -> Plate:
    """The stand-in plate of one face: its placements the face's frame at every placement,
    its holes seating the sphere on the face's sphere plane at the face's points."""
    R, seat = plate.sphere_radius, plate.seat_height
    Tf = face_frame(plate.faces[face])
    placements: dict[str, Placement] = {}
    for name, pl in plate.placements.items():
        T = pl.T_world_plate() @ Tf
        placements[face_key(name, face)] = Placement(
            face_key(name, face), tuple(float(v) for v in T[:3, 3]), rotation_to_rpy(T[:3, :3]))
    holes = {str(k): (float(u), float(v), R - seat)
             for k, (u, v) in enumerate(face_points(plate, plate.faces[face], grid))}
    return replace(plate, holes=holes, placements=placements, faces={})


@dataclass(frozen=True)
class FaceCandidates:
    """Candidate face touches: ``placement``, ``face`` (M,) ids; ``q`` (M, n) nominal
    joints; ``direction`` (M, 3) stylus (world); ``tilt`` (M,) rad from the face's inward
    normal; ``contact`` (M, 3) the sphere centre on the face's sphere plane (world, mm);
    ``normal`` (M, 3) the face's unit normal (world); ``branch`` (M,) arm branch labels."""

    placement: np.ndarray
    face: np.ndarray
    q: np.ndarray
    direction: np.ndarray
    tilt: np.ndarray
    contact: np.ndarray
    normal: np.ndarray
    branch: np.ndarray

    def __len__(self) -> int:
        return len(self.q)

    def subset(self, rows: np.ndarray) -> FaceCandidates:
        return FaceCandidates(*(getattr(self, k)[rows] for k in (
            "placement", "face", "q", "direction", "tilt", "contact", "normal", "branch")))


def face_candidates(robot, plate: Plate, faces: list[str], count: int,
                    rng: np.random.Generator, options: CandidateOptions | None = None,
                    grid: int = FACE_GRID) -> FaceCandidates:
    """About ``count`` feasible candidates per face and placement (``count / grid^2`` per
    point, at least 2), as the hole candidates are found (reach, limits, singularities, the
    face guard), each with a reachable approach ``options.approach_mm`` off the face along
    its normal, as ``optcal program`` drives a face touch. A face with none at a placement
    is warned about."""
    options = CandidateOptions() if options is None else options
    approach_mm = options.approach_mm
    options = replace(options, approach_mm=None)  # along the normal, checked below
    per_point = max(2, int(math.ceil(count / grid ** 2)))
    parts = []
    for f in faces:
        cand = generate_candidates(robot, face_plate(plate, f, grid), per_point, rng,
                                   options=options, required=False)
        key = {face_key(pl, f): pl for pl in plate.placements}
        parts.append((np.array([key[cand.groups[g][0]] for g in cand.group], dtype=object),
                      np.full(len(cand), f, dtype=object), cand))
    placement = np.concatenate([p for p, _, _ in parts])
    face = np.concatenate([f for _, f, _ in parts])

    def stacked(attr):
        return np.concatenate([getattr(c, attr) for _, _, c in parts])

    normal = np.array([plate.face_plane_world(f, p)[0] for p, f in
                       zip(placement, face, strict=True)]).reshape(-1, 3)
    contact = np.concatenate([c.seated[c.group] for _, _, c in parts])
    out = FaceCandidates(placement=placement, face=face, q=stacked("q"),
                         direction=stacked("direction"), tilt=stacked("tilt"),
                         contact=contact, normal=normal, branch=stacked("branch"))
    if approach_mm and len(out):
        out = out.subset(approach_configurations(robot, out.q, approach_mm,
                                                 out.normal).reachable)
    placement, face = out.placement, out.face

    for pl in plate.placements:
        for f in faces:
            if not np.any((placement == pl) & (face == f)):
                warnings.warn(f"placement {pl}: no feasible touch of face {f} (reach, joint "
                              "limits, singularities, the face guard or the approach)",
                              stacklevel=2)
    return out


# --------------------------------------------------------------------- information
def face_rows(robot, q: np.ndarray, normal: np.ndarray, contact: np.ndarray,
              centroid: np.ndarray, free: np.ndarray, scales: np.ndarray, at: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """The unwhitened information rows of face touches: ``n^T J`` (N, m) w.r.t. the scaled
    parameters ``free`` and ``n^T [I3, -skew(y - centroid)]`` (N, 6) w.r.t. the placement's
    small rigid motion (translation mm, rotation rad about ``centroid`` (N, 3)), ``y`` the
    contact (N, 3): d r / d (theta, pose) of ``r = n . p(q, theta) - d(pose)`` up to the
    sign of the pose part."""
    J = scaled_jacobians(robot, q, free, scales, at=at)
    D = np.concatenate([np.broadcast_to(np.eye(3), (len(q), 3, 3)),
                        -skew(np.asarray(contact) - np.asarray(centroid))], axis=2)
    return np.einsum("ni,nij->nj", normal, J), np.einsum("ni,nij->nj", normal, D)


def group_centroids(model: InformationModel, cand: CandidateSet) -> dict[str, tuple[int,
                                                                                np.ndarray]]:
    """{placement: (elimination group label, centroid (3,))} of the hole candidates'
    blocks (``InformationModel.blocks`` of every candidate)."""
    obs = _touch_observation(model.calibration, cand.placement, cand.hole, model.plate,
                             cand.seated[cand.group])
    targets = obs.targets(obs.nuisance0)
    out = {}
    for pl in dict.fromkeys(cand.placement.tolist()):
        rows = np.flatnonzero(cand.placement == pl)
        out[pl] = (int(obs.group[rows[0]]), targets[rows].mean(axis=0))
    return out


def face_blocks(model: InformationModel, cand: CandidateSet, faces: FaceCandidates
                ) -> GroupBlocks:
    """The whitened blocks of the face candidates in the hole candidates' elimination groups
    (the calibration with the plate pattern): each touch's row first of three, times
    ``seat / sqrt(n^T C n)``, ``C = seat^2 I + Jq Sq Jq^T``."""
    centroids = group_centroids(model, cand)
    group = np.array([centroids[p][0] for p in faces.placement], dtype=int)
    centre = np.array([centroids[p][1] for p in faces.placement]).reshape(-1, 3)
    Jn, Dn = face_rows(model.robot, faces.q, faces.normal, faces.contact, centre, model.free,
                       model.scales, model.at)
    seat = model.shop.seat_noise_mm
    Jq = model_for(model.robot).jacobian_q(faces.q, model.at) \
        * model.shop.joint_sigmas(model.robot)
    nJq = np.einsum("ni,nij->nj", faces.normal, Jq)
    w = seat / np.sqrt(seat ** 2 + np.einsum("nj,nj->n", nJq, nJq))
    J = np.zeros((len(faces), 3, Jn.shape[1]))
    D = np.zeros((len(faces), 3, 6))
    J[:, 0], D[:, 0] = w[:, None] * Jn, w[:, None] * Dn
    return GroupBlocks.build(J, D, group)


def joined(a: GroupBlocks, b: GroupBlocks) -> GroupBlocks:
    """The blocks of a's touches followed by b's."""
    return GroupBlocks(*(np.concatenate([getattr(a, k), getattr(b, k)])
                         for k in ("JJ", "JD", "DD", "group", "J", "D")))


# --------------------------------------------------------------------- design
@dataclass(frozen=True)
class FaceDesign:
    """The plan with faces: ``holes`` the hole candidates kept, ``faces`` the face
    candidates chosen (indices into ``FaceCandidates``), and the design criterion of the
    hole plan alone (``holes_only``) and with the faces (``with_faces``) at the same number
    of touches; ``swaps`` made."""

    holes: np.ndarray
    faces: np.ndarray
    holes_only: float
    with_faces: float
    swaps: int


def mixed_exchange(blocks: GroupBlocks, hole_group: np.ndarray, is_face: np.ndarray,
                   placement: np.ndarray, start: np.ndarray, K: int, criterion: Criterion,
                   gram: np.ndarray | None, T: np.ndarray, max_sweeps: int = FACE_SWEEPS
                   ) -> tuple[np.ndarray, float, float, int]:
    """Single swaps from the hole plan ``start`` over hole and face candidates (whitened
    ``blocks`` by ``T``; ``hole_group`` (N,) the (placement, hole) label of the hole
    candidates, -1 for faces; ``placement`` (N,) labels): a hole touch for its hole's
    candidates or a face candidate of its placement (not its hole's last touch), a face
    touch for its placement's face candidates or a hole below K touches. Returns (selection,
    start value, final value, swaps)."""
    sel = [int(i) for i in start]
    state = SwapState.of(blocks, np.array(sel))
    if state is None:
        raise PlanningError(None, "the hole plan's information is singular: no face touches "
                            "planned")
    value = first = criterion_value(state.M, criterion, gram, T)
    swaps = 0
    for _ in range(max_sweeps):
        improved = False
        for pos in range(len(sel)):
            old = sel[pos]
            counts = np.bincount(hole_group[sel][hole_group[sel] >= 0],
                                 minlength=int(hole_group.max()) + 1)
            faces_here = is_face & (placement == placement[old])
            if is_face[old]:
                short = np.flatnonzero(counts < K)
                allowed = faces_here | ((placement == placement[old])
                                        & np.isin(hole_group, short))
            else:
                allowed = hole_group == hole_group[old]
                if counts[hole_group[old]] > 1:
                    allowed = allowed | faces_here
            allowed[sel] = False
            cands = np.flatnonzero(allowed)
            if cands.size == 0:
                continue
            vals = scores_woodbury(blocks, state, old, cands, criterion, gram, T)
            scores = vals if criterion.maximise else -vals
            best = int(np.argmax(scores))
            if scores[best] > score(value, criterion) + 1e-9 * max(1.0, abs(value)):
                trial = list(sel)
                trial[pos] = int(cands[best])
                new_state = SwapState.of(blocks, np.array(trial))
                if new_state is None:
                    continue
                sel, state = trial, new_state
                value = criterion_value(state.M, criterion, gram, T)
                swaps += 1
                improved = True
        if not improved:
            break
    return np.array(sel, dtype=int), first, value, swaps


def design_faces(hole_blocks: GroupBlocks, cand: CandidateSet, fblocks: GroupBlocks,
                 faces: FaceCandidates, selection: np.ndarray, K: int, criterion: Criterion,
                 gram: np.ndarray | None) -> FaceDesign:
    """The hole plan ``selection`` (K per hole) exchanged with the face candidates at the
    same number of touches (``mixed_exchange``)."""
    blocks = joined(hole_blocks, fblocks)
    n_holes = len(cand)
    is_face = np.arange(len(blocks.JJ)) >= n_holes
    placement = np.concatenate([cand.placement, faces.placement]).astype(str)
    hole_group = np.concatenate([cand.group, np.full(len(faces), -1)])
    wb, T = whiten(blocks, placement, K * len(cand.groups))
    sel, first, value, swaps = mixed_exchange(wb, hole_group, is_face, placement, selection,
                                              K, criterion, gram, T)
    sel = np.sort(sel)
    return FaceDesign(holes=sel[sel < n_holes], faces=sel[sel >= n_holes] - n_holes,
                      holes_only=first, with_faces=value, swaps=swaps)


def faces_summary(design: FaceDesign, faces: FaceCandidates, criterion: Criterion,
                  noise_mm: float, names: list[str]) -> dict:
    """What the faces buy, for the plan document: the faces, the face touches per
    placement and face, and the design criterion (with I: the predicted error, mm) of the
    hole touches alone and with the faces at the same number of touches."""
    per: dict[str, dict[str, int]] = {}
    for pl in dict.fromkeys(faces.placement.tolist()):  # the plate's placement order
        for f in names:
            count = int(np.sum((faces.placement[design.faces] == pl)
                               & (faces.face[design.faces] == f)))
            if count:
                per.setdefault(str(pl), {})[str(f)] = count
    out = {"faces": list(names), "candidates": len(faces), "criterion": criterion.value,
           "touches": int(len(design.holes) + len(design.faces)),
           "face_touches": int(len(design.faces)), "per_face": per, "swaps": design.swaps,
           "holes_only": design.holes_only, "with_faces": design.with_faces}
    if criterion is Criterion.I:
        out["holes_only_mm"] = noise_mm * math.sqrt(max(design.holes_only, 0.0))
        out["with_faces_mm"] = noise_mm * math.sqrt(max(design.with_faces, 0.0))
    return out


def faces_asked(plate: Plate, faces: str | list[str] | None) -> list[str]:
    """The faces to plan: ``None`` every declared face, ``"none"`` none, ``"all"`` every
    declared one, else the ids given (text or a list), each declared (PlanningError
    otherwise)."""
    if faces == "all" and not plate.faces:
        raise PlanningError(None, "--faces all: the plate file declares no faces:")
    if faces is None or faces == "all":
        return list(plate.faces)
    if faces == "none":
        return []
    ids = [f.strip() for f in faces.split(",")] if isinstance(faces, str) else list(faces)
    for f in ids:
        if f not in plate.faces:
            known = ", ".join(plate.faces) or "none"
            raise PlanningError(None, f"face '{f}' is not declared in the plate file's "
                                f"faces: (declared: {known})")
    return list(dict.fromkeys(ids))
