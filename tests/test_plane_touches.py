"""Plane touches in identification: residuals along the normal and their Jacobians, both
solvers agreeing, what planes alone identify and what hole touches or a known face add."""

import warnings

import casadi as ca
import numpy as np
import pytest

from optcal.identify import build_problem, make_options, solve
from optcal.model.kinematics import sphere_positions
from optcal.observations import PlaneTouches, PlatePattern, flatness
from tests.plane_data import experiment, measurements


def _problem(holes, faces, with_plate, **options):
    nominal, plate, _, he, fe = experiment()
    meas = measurements(nominal, he if holes else None, fe if faces else None,
                        plate if with_plate else None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_problem(nominal, meas, plate if with_plate else None,
                             make_options(terms=(), **options))


@pytest.mark.parametrize("with_plate", [False, True])
def test_residual_jacobians_match_finite_differences(with_plate):
    problem = _problem(True, True, with_plate)
    kinds = [type(o) for o in problem.observations]
    assert (PlatePattern in kinds) if with_plate else (PlaneTouches in kinds)
    rng = np.random.default_rng(3)
    x = problem.x0 + 0.01 * rng.normal(size=problem.x0.size)
    r, Jx, Jn = problem.linearise(x)
    assert np.allclose(r, problem.residuals(x))
    h = 1e-6
    for j in rng.choice(problem.n_free, 5, replace=False):
        e = np.zeros_like(x)
        e[j] = h
        fd = (problem.residuals(x + e) - problem.residuals(x - e)) / (2 * h)
        assert np.abs(fd - Jx[:, :, j]).max() < 1e-6
    start = problem.n_free
    for o, s, jn in zip(problem.observations, problem.observations.spans, Jn, strict=True):
        for k in range(o.n_local):  # the first group's nuisance, one entry at a time
            e = np.zeros_like(x)
            e[start + k] = h
            fd = (problem.residuals(x + e) - problem.residuals(x - e))[s] / (2 * h)
            rows = o.group == 0
            assert np.abs(fd[rows] - jn[rows, :, k]).max() < 1e-6
        start += o.n_nuisance


@pytest.mark.parametrize("with_plate", [False, True])
def test_casadi_residual_is_the_numpy_one(with_plate):
    problem = _problem(True, True, with_plate)
    rng = np.random.default_rng(4)
    x = problem.x0 + 0.01 * rng.normal(size=problem.x0.size)
    pos = problem.probe_points(problem.parameters_of(x))
    for o, v, s in zip(problem.observations, problem.observations.parts(problem.nuisance_of(x)),
                       problem.observations.spans, strict=True):
        p, nu = ca.SX.sym("p", 3), ca.SX.sym("nu", o.n_local)
        a = ca.SX.sym("a", o.row_data().shape[1])
        f = ca.Function("r", [p, nu, a], [o.residual_ca(p, nu, a)])
        expected = o.residuals(v, pos[s])
        for k in (0, len(o) // 2, len(o) - 1):
            got = np.asarray(f(pos[s][k], v[o.group[k]], o.row_data()[k])).ravel()
            assert np.allclose(got, expected[k], atol=1e-9)


def test_plane_residual_is_the_distance_to_the_plane():
    problem = _problem(False, True, False)
    obs = problem.observations.observations[0]
    r = problem.residuals(problem.x0)
    pos = problem.probe_points(problem.p0)
    for g in range(obs.n_groups):
        rows = obs.group == g
        # at the start each plane is the best plane of its nominal points
        assert np.sqrt(np.mean(np.sum(r[rows] ** 2, axis=1))) == pytest.approx(
            flatness(pos[rows]), rel=1e-9)
    assert problem.noise_dof(problem.n_touches) == \
        problem.n_touches - problem.n_free - problem.n_nuisance


@pytest.mark.parametrize("holes,with_plate", [(False, False), (True, False), (True, True)])
def test_gauss_newton_and_ipopt_agree(holes, with_plate):
    problem = _problem(holes, True, with_plate)
    a = solve(problem)
    b = solve(build_problem(problem.robot, problem.meas, problem.plate,
                            make_options(terms=(), method="nlp")))
    assert np.abs(a.robot.parameters() - b.robot.parameters()).max() < 1e-5


def test_what_planes_identify_and_what_holes_or_a_known_face_restore():
    planes = _problem(False, True, False).identifiability
    holes_and_planes = _problem(True, True, False).identifiability
    known_face = _problem(True, True, True).identifiability
    assert not planes.scale_observable  # a plane fixes no length scale
    assert not holes_and_planes.scale_observable
    assert known_face.scale_observable  # the hole pattern and the face's offset do
    assert len(planes.free) < len(known_face.free)
    assert set(planes.free) <= set(known_face.free)
    assert len(holes_and_planes.free) >= len(planes.free)


def test_a_known_face_fits_the_truth_exactly():
    """Error-free face touches of the true robot lie on the known face: zero residual at
    the truth's parameters and the placement's true pose."""
    nominal, plate, truth, he, fe = experiment()
    placement = fe.placement[0]
    centres = sphere_positions(truth, fe.q_true[fe.placement == placement])
    n, d = plate.face_plane_world("top", placement)
    seat = np.abs(centres @ n - d)
    assert seat.max() < 0.06  # the seating noise (0.01 mm) along the normal only


def test_a_plane_touched_three_times_is_dropped_with_a_warning():
    nominal, plate, _, he, fe = experiment()
    meas = measurements(nominal, he, fe)
    keep = np.flatnonzero(~meas.is_plane | (np.cumsum(meas.is_plane) <= 3))
    with pytest.warns(UserWarning, match="plane top of placement A was touched 3 times"):
        problem = build_problem(nominal, meas.subset(keep), None, make_options(terms=()))
    assert all(type(o) is not PlaneTouches or "A/top" not in o.labels
               for o in problem.observations)


def test_simulate_rests_the_probe_on_declared_faces(tmp_path):
    import yaml

    from optcal.cli import main
    from optcal.files.io_utils import dump_yaml
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot
    from tests.conftest import PLATE_PATH, robot_path

    doc = yaml.safe_load(PLATE_PATH.read_text())
    doc["faces"] = {"top": {"point": [0, 0, 0], "normal": [0, 0, 1]}}
    plate_file = tmp_path / "plate.yaml"
    plate_file.write_text(dump_yaml(doc))
    out, truth = tmp_path / "d.csv", tmp_path / "t.yaml"
    assert main(["simulate", str(robot_path("ur5")), str(plate_file), "--out", str(out),
                 "--truth", str(truth), "--touches", "2", "--face-touches", "6",
                 "--face-bowl", "0.3", "--preset", "real"]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:3] == ["placement", "hole", "plane"]
    robot, plate = load_robot(robot_path("ur5")), load_plate(plate_file)
    meas = load_measurements(out, robot, plate)
    assert meas.is_plane.sum() == 12 and set(meas.plane[meas.is_plane]) == {"top"}
    true_robot = load_robot(truth)
    for placement in plate.placements:
        rows = meas.is_plane & (meas.placement == placement)
        n, d = plate.face_plane_world("top", placement)
        height = sphere_positions(true_robot, meas.q[rows]) @ n - d
        assert 0.1 < np.std(height) < 1.0  # the bowl (0.3 mm RMS), seating noise 0.09 mm
    assert main(["simulate", str(robot_path("ur5")), str(plate_file), "--out", str(out),
                 "--truth", str(truth), "--face-touches", "0"]) == 0
    assert "plane" not in out.read_text().splitlines()[0]


def test_validate_scores_flatness_per_placement_and_overall():
    from optcal.validate import score_model, table_rows

    nominal, plate, truth, he, fe = experiment()
    meas = measurements(nominal, he, fe)
    doc = score_model(truth, meas, plate)
    placement = doc["placements"]["A"]
    assert placement["touches"] == 30 and placement["plane_touches"] == 12
    pos = sphere_positions(truth, meas.q[meas.is_plane & (meas.placement == "A")])
    assert placement["flatness_mm"] == pytest.approx(flatness(pos), rel=1e-9)
    assert 0.003 < placement["flatness_mm"] < 0.03  # the true robot: the seating noise
    assert doc["overall"]["plane_touches"] == 24
    nominal_doc = score_model(nominal, meas, plate)
    assert nominal_doc["overall"]["flatness_mm"] > 3 * doc["overall"]["flatness_mm"]
    only = score_model(truth, measurements(nominal, None, fe))
    assert "consistency_mm" not in only["placements"]["A"]
    labels = {label for _, label, _ in table_rows({"models": [only]})}
    assert "flatness mm" in labels


@pytest.mark.parametrize("holes,with_plate", [(False, False), (True, True)])
def test_information_is_the_schur_complement_of_the_residual_jacobians(holes, with_plate):
    """The uncertainty's information (nuisance eliminated by the observations' geometry)
    against the Schur complement of the exact residual Jacobians, at the fit (which also
    carry the residual times the normal's derivative: a difference of under 2 %)."""
    problem = _problem(holes, True, with_plate)
    x = solve(problem).fit_state[1].x
    r, Jx, Jn = problem.linearise(x)
    M = np.einsum("nki,nkj->ij", Jx, Jx)
    for o, s, jn in zip(problem.observations, problem.observations.spans, Jn, strict=True):
        for g in range(o.n_groups):
            rows = np.flatnonzero(o.group == g)
            A, B = Jx[s][rows].reshape(-1, problem.n_free), jn[rows].reshape(-1, o.n_local)
            M -= A.T @ B @ np.linalg.pinv(B.T @ B) @ B.T @ A
    A = problem.information_jacobian(x) * problem.scales
    d = np.sqrt(np.diag(M))
    assert np.abs((A.T @ A - M) / np.outer(d, d)).max() < 0.02


def test_planned_face_touches_rest_on_the_face_at_the_planned_orientation():
    from optcal.model.kinematics import model_for
    from optcal.simulate import simulate_planned_face_touches

    nominal, plate, truth, _, faces = experiment()
    q_plan = faces.q_true[:6]
    rng = np.random.default_rng(1)
    planned = simulate_planned_face_touches(truth, nominal, plate, faces.placement[:6],
                                            faces.plane[:6], q_plan, rng, seat_noise=0.0,
                                            joint_noise=0.0)
    centre = sphere_positions(truth, planned.q_true)
    for k, (pl, f) in enumerate(zip(planned.placement, planned.plane, strict=True)):
        n, d = plate.face_plane_world(f, pl)
        assert float(n @ centre[k]) == pytest.approx(d, abs=1e-6)  # on the sphere plane
    R_nom = model_for(nominal).pose(q_plan, nominal.parameters())[:, :3, :3]
    R_true = model_for(truth).pose(planned.q_true, truth.parameters())[:, :3, :3]
    assert np.allclose(R_nom, R_true, atol=1e-7)
    assert list(planned.touch) == [1, 2, 3, 4, 5, 6]
    assert np.allclose(planned.q_recorded, planned.q_true)
