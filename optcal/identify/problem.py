"""The identification problem: everything a fit needs, built apart from solving it.

``build_problem(robot, meas, plate, options)`` returns an inspectable, immutable
``IdentificationProblem``:

- the rows used (touches of holes, instrument points) grouped into observations, one per
  kind present (``optcal.observations.observations_of``: with a plate the touches are one
  unknown pose per placement, without one unknown point per hole, holes touched once
  dropped; instrument points one unknown pose per set-up);
- the parameter layout (``optcal.model.params``: the geometry, and the joint terms of
  ``options.terms`` or of the robot, ``optcal.model.joint_terms``, with their basis at the rows);
- the identifiable parameters (``optcal.identify.identifiability.analyse``), their column scales,
  bounds and optional prior;
- the variables ``x = [corrections (m, scaled: delta = scales * x, mm and mm-at-the-lever
  for angles); nuisance (stacked per observation)]``, their start ``x0`` and box ``lbx, ubx``.

It evaluates residuals ``r_i = p_world_sphere(q_i, p0 + E delta) - c_i(nuisance)`` (mm) and
their Jacobians (``linearise``) for the solvers of ``optcal.identify.solvers``, which import
it; it imports none of them.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from optcal.exceptions import ModelError, UnidentifiableError
from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.identify.identifiability import Identifiability, Reason, analyse, column_scales
from optcal.identify.options import IdentifyOptions
from optcal.model.joint_terms import TermFamily, split_parameters, term_basis, term_names
from optcal.model.kinematics import model_for, row_points, sphere_jacobian, sphere_positions
from optcal.model.params import ParameterLayout
from optcal.model.priors import prior_sigmas
from optcal.model.robot import Robot
from optcal.observations import Observation, ObservationSet, group_rows, observations_of

SUBSAMPLE_TOUCHES = 1500  # above: the coarse first stage uses at most about this many rows
ANALYSIS_TOUCHES = 600  # likewise for the rank analysis


@dataclass(frozen=True)
class IdentificationProblem:
    """Everything a fit needs, inspectable before solving.

    Arrays over the used rows (N), in problem order (observation by observation, each sorted
    by group): ``rows`` (N,) indices into ``meas``; ``q`` (N, n) internal units (the read
    values). ``observations`` their ``ObservationSet``. ``layout`` the parameter layout (with
    joint terms: ``basis`` (N, k, 3) their ``term_basis`` at q, else None). ``free`` indices
    into the P-vector of the layout; ``scales``
    (m,) column scales of the free parameters (delta = scales * x); ``bound_internal`` (m,)
    half-widths in mm / rad; ``lbx``/``ubx`` bounds and ``x0`` start of all variables;
    ``prior_precision`` (m,) of the scaled corrections (0: none).
    """

    robot: Robot
    meas: Measurements
    plate: Plate | None
    options: IdentifyOptions
    rows: np.ndarray
    q: np.ndarray
    observations: ObservationSet
    layout: ParameterLayout
    basis: np.ndarray | None
    identifiability: Identifiability
    free: np.ndarray
    p0: np.ndarray
    scales: np.ndarray
    bound_internal: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    x0: np.ndarray
    prior_precision: np.ndarray
    dropped_holes: tuple[dict, ...]
    warnings: tuple[str, ...]

    # ----------------------------------------------------------------- sizes, names
    @property
    def n_touches(self) -> int:
        """Rows used (touches and instrument points)."""
        return len(self.q)

    @property
    def n_free(self) -> int:
        return len(self.free)

    @property
    def n_nuisance(self) -> int:
        return self.observations.n_nuisance

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(self.identifiability.names[k] for k in self.free)

    @property
    def placements(self) -> tuple[str, ...]:
        """The placements (plate placements and instrument set-ups) of the used rows."""
        return tuple(dict.fromkeys(self.meas.placement[self.rows].tolist()))

    # ----------------------------------------------------------------- variables
    def parameters_of(self, x: np.ndarray) -> np.ndarray:
        """The full parameter vector (P,) of variables x."""
        p = self.p0.copy()
        p[self.free] += self.scales * np.asarray(x)[:self.n_free]
        return p

    def nuisance_of(self, x: np.ndarray) -> np.ndarray:
        """The stacked nuisance part of x."""
        return np.asarray(x, dtype=float)[self.n_free:]

    def targets(self, x: np.ndarray) -> np.ndarray:
        """Where each row's probe point should be (N, 3), for variables x."""
        return self.observations.targets(self.nuisance_of(x))

    # ----------------------------------------------------------------- evaluation
    def _basis(self, q: np.ndarray | None, rows: np.ndarray | None = None):
        """The joint-term basis at the rows (q None; ``rows`` a subset) or at any q."""
        if not self.layout.term_joints:
            return None
        if q is not None:
            return term_basis(self.robot, q)
        return self.basis if rows is None else self.basis[rows]

    def row_sides(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(probe scale (M,), flange offset (M, 3)) of the rows (default all): what each
        row's robot side is (``Observation.probe_scale``, ``flange_offset``)."""
        scale = self.observations.probe_scale()
        offset = self.observations.flange_offset()
        return (scale, offset) if rows is None else (scale[rows], offset[rows])

    def probe_points(self, p: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """The robot side (M, 3) mm of the rows (default all; ``rows`` indices or a mask)
        for the parameter vector p (of the layout): the probe points, and for orientation
        rows the flange's axes at their lever (``row_sides``)."""
        q = self.q if rows is None else self.q[rows]
        scale, offset = self.row_sides(rows)
        if np.any(scale != 1.0) or np.any(offset):
            return row_points(self.robot, q, p, scale, offset, layout=self.layout,
                              basis=self._basis(None, rows), jacobian=False)[0]
        if not self.layout.term_joints:
            return model_for(self.robot).position(q, p)
        geometric, values = split_parameters(self.layout, p)
        q_eff = q.copy()
        q_eff[:, np.asarray(self.layout.term_joints) - 1] += np.einsum(
            "nkt,kt->nk", self._basis(None, rows), values)
        return model_for(self.robot).position(q_eff, geometric)

    def positions(self, x: np.ndarray, q: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Probe points (M, 3) and their Jacobian (M, 3, m) w.r.t. the scaled corrections x,
        at the rows' joint values (default: the rows' robot sides, ``row_sides``) or at any
        q (M, n)."""
        if q is None:
            pos, Jp = row_points(self.robot, self.q, self.parameters_of(x), *self.row_sides(),
                                 layout=self.layout, basis=self._basis(None))
        else:
            pos, Jp = sphere_jacobian(self.robot, q, self.parameters_of(x), layout=self.layout,
                                      basis=self._basis(q))
        return pos, Jp[:, :, self.free] * self.scales

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Row residuals (N, 3) mm: probe point minus its target (along the row's normal
        for a row measured along one only, ``Observation.residuals``)."""
        pos = self.probe_points(self.parameters_of(x))
        parts = self.observations.parts(self.nuisance_of(x))
        if not parts:
            return pos
        return np.concatenate([o.residuals(v, pos[s]) for o, v, s in zip(
            self.observations, parts, self.observations.spans, strict=True)])

    def linearise(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Residuals r (N, 3), d r / d corrections (N, 3, m) and, per observation, d r / d
        the row's own group nuisance (N_o, 3, n_local) (``Observation.linearise``)."""
        pos, Jp = self.positions(x)
        parts = self.observations.parts(self.nuisance_of(x))
        out = [o.linearise(v, pos[s], Jp[s]) for o, v, s in zip(
            self.observations, parts, self.observations.spans, strict=True)]
        if not out:
            return pos, Jp, []
        return (np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]),
                [o[2] for o in out])

    def information_jacobian(self, x: np.ndarray, used: np.ndarray | None = None
                             ) -> np.ndarray:
        """The nuisance-eliminated Jacobian (3N', m) of the used rows (default all) w.r.t. the
        internal corrections of the free parameters (mm per mm / rad), at variables x."""
        pos, Jx = self.positions(x)
        A = self.observations.eliminate(Jx / self.scales, self.targets(x), used)
        return A.reshape(-1, self.n_free)

    def position_jacobian(self, x: np.ndarray, q: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Probe points (M, 3) and their Jacobian (M, 3, m) w.r.t. the internal corrections
        (mm per mm / rad) at any joint values q (M, n)."""
        pos, Jx = self.positions(x, q)
        return pos, Jx / self.scales

    @property
    def residual_dims(self) -> np.ndarray:
        """Degrees of freedom (N,) of each row's residual: 3, or 1 for a plane touch or an
        orientation's row (``Observation.residual_dims``)."""
        return self.observations.residual_dims()

    def noise_dof(self, n_used: int, used: np.ndarray | None = None) -> int:
        """Degrees of freedom of the residuals: the used rows' residual dimensions (3 per
        row, 1 per plane touch; ``used`` (N,) bool, else ``n_used`` rows of the mean
        dimension) minus m and the nuisance."""
        dims = self.residual_dims
        total = (int(dims[np.asarray(used, dtype=bool)].sum()) if used is not None
                 else int(round(n_used * float(dims.mean()))) if dims.size else 3 * n_used)
        return max(total - self.n_free - self.n_nuisance, 1)

    def subproblem(self, rows: np.ndarray) -> IdentificationProblem:
        """The same problem (identifiable set, bounds, nuisance layout) on a subset of its
        rows (increasing indices) that keeps every group: its variables are the full
        problem's."""
        rows = np.asarray(rows, dtype=int)
        return replace(self, rows=self.rows[rows], q=self.q[rows],
                       basis=None if self.basis is None else self.basis[rows],
                       observations=self.observations.subset(rows))


# --------------------------------------------------------------------- building
def _bounds(layout, free: np.ndarray, options: IdentifyOptions) -> np.ndarray:
    for name in options.bounds:
        layout.index(name)  # raises for an unknown name
    out = []
    for k in free:
        name = layout.names[k]
        if name in options.bounds:
            value = float(options.bounds[name])
        elif layout.is_compliance()[k]:
            value = options.compliance_bound
        else:
            value = options.angle_bound if layout.is_angle()[k] else options.length_bound
        if not (math.isfinite(value) and value > 0):
            raise ModelError(f"the bound of {name} must be a positive number, got {value}")
        out.append(value)
    return np.array(out)


def thin_rows(group: np.ndarray, limit: int = SUBSAMPLE_TOUCHES) -> np.ndarray:
    """Indices of at most about ``limit`` rows, every group kept with at least 2 of its rows
    (or all it has), evenly spaced within the group; all rows when few."""
    group = np.asarray(group)
    if len(group) <= limit:
        return np.arange(len(group))
    members = group_rows(group)
    per = max(2, int(math.ceil(limit / len(members))))
    keep = []
    for rows in members:
        if len(rows) > per:
            rows = rows[np.unique(np.linspace(0, len(rows) - 1, per).round().astype(int))]
        keep.append(rows)
    return np.sort(np.concatenate(keep))


def _observations(robot: Robot, meas: Measurements, plate: Plate | None
                  ) -> tuple[list[tuple[np.ndarray, Observation]], list[dict]]:
    """(rows in meas, observation) of every kind present, each sorted by group, and the
    dropped holes."""
    positions = sphere_positions(robot, meas.q) if len(meas) else np.zeros((0, 3))
    parts, dropped = observations_of(robot, meas, plate, positions)
    sorted_out = []
    for rows, obs in parts:  # rows sorted by group (stable), for the group sums of the solvers
        order = np.argsort(obs.group, kind="stable")
        sorted_out.append((rows[order], obs.subset(order)))
    return sorted_out, dropped


def problem_layout(robot: Robot, options: IdentifyOptions
                   ) -> tuple[ParameterLayout, tuple[str, ...]]:
    """The parameter layout of a fit and the joint terms it leaves out: with joint terms
    when ``options.terms`` asks for some or the robot already has some (kept at their
    values); ModelError for compliance without link masses."""
    families = tuple(TermFamily(f) for f in options.terms)
    if TermFamily.COMPLIANCE in families and not robot.has_inertials:
        raise ModelError(f"robot '{robot.name}' has no link masses: joint compliance under "
                         "gravity needs mass and com on its joints (optcal import-urdf "
                         "carries a URDF's inertials)")
    with_terms = bool(families or robot.has_terms) and bool(robot.term_joints)
    layout = robot.layout(terms=with_terms)
    modelled = set(term_names(robot, families))
    left_out = tuple(n for n in layout.names[layout.terms] if n not in modelled)
    return layout, left_out


def build_problem(robot: Robot, meas: Measurements, plate: Plate | None = None,
                  options: IdentifyOptions | None = None, *,
                  not_informed: tuple[str, ...] = ()) -> IdentificationProblem:
    """The identification problem of the rows ``meas`` on the model ``robot``.

    Groups the rows into observations, drops holes touched fewer than twice or never at
    another orientation (without the plate; with a warning), decides the identifiable
    parameters (``not_informed``: names a fit found not informed against their prior, kept
    at it), sets bounds, the prior (``optcal.model.priors``) and the start (corrections 0,
    nuisance from the nominal model). ``UnidentifiableError`` when nothing can be
    identified (``optcal.identify.identify`` then leaves the model unchanged).
    """
    options = options or IdentifyOptions()
    parts, dropped = _observations(robot, meas, plate)
    notes: list[str] = []
    for d in dropped:
        what = d.get("what", f"hole {d['hole']}")
        msg = (f"{what} of placement {d['placement']} was {d['reason']}: it carries no "
               "information" + ("" if "what" in d else " without the plate pattern")
               + " and is dropped")
        warnings.warn(msg, stacklevel=2)
        notes.append(msg)
    if not parts and dropped:
        raise UnidentifiableError([], "every hole was touched once or at one orientation "
                                  "only, which without the plate pattern tells nothing about "
                                  "the robot: touch each hole at several orientations "
                                  "(optcal plan), or give --plate")
    if not parts:
        raise UnidentifiableError([], "no hole is touched twice or more and no point is "
                                  "measured: nothing to identify")
    rows = np.concatenate([r for r, _ in parts])
    noise = options.orientation_noise
    obs = ObservationSet(tuple(o if noise is None else o.weighted(*noise) for _, o in parts))
    q = meas.q[rows]
    layout, left_out = problem_layout(robot, options)
    basis = term_basis(robot, q) if layout.term_joints else None
    analysed = thin_rows(obs.row_groups(), ANALYSIS_TOUCHES)
    ident = analyse(robot, q[analysed], obs.subset(analysed),
                    rng=np.random.default_rng(options.seed), fixed=options.fixed,
                    free=options.free, tolerance=options.rank_tolerance,
                    not_informed=not_informed, layout=layout,
                    basis=None if basis is None else basis[analysed],
                    not_modelled=left_out)
    free = ident.free
    if free.size == 0:
        raise UnidentifiableError([], "no parameter is identifiable from these data")
    if not ident.scale_observable:
        kept = [n for n, r in zip(ident.names, ident.reasons, strict=True)
                if r is Reason.SCALE]
        notes.append("the overall scale is not observable: no plate pattern and no prismatic "
                     "joint moving within a hole's touches"
                     + "".join(dict.fromkeys(o.scale_note for o in obs))
                     + f"; {', '.join(kept)} "
                     "kept at the nominal value, so the calibrated lengths keep the nominal's "
                     "overall scale (use --plate for a length reference)")
    scales = column_scales(robot, layout)[free]
    bound = _bounds(layout, free, options)
    sigma = prior_sigmas(robot, overrides=options.prior, tolerance=options.prior_class,
                         layout=layout)
    precision = np.zeros(len(free)) if sigma is None else (scales / sigma[free]) ** 2
    nuisance0 = obs.nuisance0()
    x0 = np.concatenate([np.zeros(len(free)), nuisance0])
    lbx = np.concatenate([-bound / scales, np.full(nuisance0.size, -np.inf)])
    ubx = np.concatenate([bound / scales, np.full(nuisance0.size, np.inf)])
    return IdentificationProblem(
        robot=robot, meas=meas, plate=plate, options=options, rows=rows, q=q,
        observations=obs, layout=layout, basis=basis, identifiability=ident, free=free,
        p0=robot.parameters(terms=bool(layout.term_joints)),
        scales=scales, bound_internal=bound, lbx=lbx, ubx=ubx, x0=x0,
        prior_precision=precision, dropped_holes=tuple(dropped), warnings=tuple(notes))
