import numpy as np
import pytest

from optcal.alignment import evaluate_models
from optcal.exceptions import UnidentifiableError
from optcal.files.plate import load_plate
from optcal.identify.paper_method import (
    consecutive_pairs,
    difference_rms,
    identify_paper,
    length_indices,
    length_scale,
    paper_parameter_names,
)
from optcal.model.kinematics import model_for
from optcal.model.params import layout_for
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import simulated

PLATE = load_plate(PLATE_PATH)


@pytest.fixture(scope="module")
def industrial_paper():
    nominal = load_robot(robot_path("industrial6r"))
    return (nominal, *simulated(nominal, PLATE, 8, ErrorPreset.PAPER))


@pytest.fixture(scope="module")
def p5r_data():
    nominal = load_robot(robot_path("paper-p5r"))
    seeds = {ErrorPreset.INDUSTRIAL: 2, ErrorPreset.PAPER: 4}
    return {preset: (nominal, *simulated(nominal, PLATE, seed, preset))
            for preset, seed in seeds.items()}


def test_parameters_are_joint_and_tool_never_base():
    robot = load_robot(robot_path("industrial6r"))
    names = paper_parameter_names(robot)
    assert len(names) == 4 * 6 + 1 + 3  # beta only on row 2, which declares it
    assert "beta2" in names and "beta3" not in names
    assert not any(n.startswith("base") for n in names)


def test_uniform_shrinking_solves_the_difference_equations_exactly(industrial_paper):
    """The fact behind the shrinking: positions of an all-revolute robot are homogeneous of
    degree 1 in its lengths, so (J_k+1 - J_k) L = p(q_k+1) - p(q_k) for the lengths L."""
    nominal, _, _, meas = industrial_paper
    i, j, _ = consecutive_pairs(meas)
    model, p0 = model_for(nominal), nominal.parameters()
    idx = length_indices(nominal)
    jac = model.jacobian_p(meas.q, p0)[:, :, idx]
    pos = model.position(meas.q, p0)
    lhs = (jac[j] - jac[i]) @ p0[idx]
    rhs = pos[j] - pos[i]
    assert np.abs(rhs).max() > 1.0  # the nominal does not fit the data
    assert np.abs(lhs - rhs).max() < 1e-9 * np.abs(rhs).max()


def test_design_matrix_matches_finite_differences(industrial_paper):
    nominal, _, _, meas = industrial_paper
    layout = layout_for(nominal.n_joints)
    p0 = nominal.parameters()
    model = model_for(nominal)
    q = meas.q[:4]
    for name in ("a3", "theta2", "beta2", "tool_z"):
        k = layout.index(name)
        h = 1e-6
        dp = np.zeros_like(p0)
        dp[k] = h
        fd = (model.position(q, p0 + dp) - model.position(q, p0 - dp)) / (2 * h)
        assert np.abs(model.jacobian_p(q, p0)[:, :, k] - fd).max() < 1e-5


@pytest.mark.parametrize("name", ["industrial6r", "ur5"])
def test_the_min_norm_step_shrinks_an_all_revolute_robot(name, industrial_paper):
    if name == "industrial6r":
        nominal, truth, _, meas = industrial_paper
    else:
        nominal = load_robot(robot_path(name))
        truth, _, meas = simulated(nominal, PLATE, 3, ErrorPreset.INDUSTRIAL)
    result = identify_paper(nominal, meas)
    assert result.rank < result.n_parameters
    assert result.n_equations == 3 * 4 * 12
    # the lengths came out far too small, whatever the size of the true errors
    assert length_scale(truth, nominal) == pytest.approx(1.0, abs=0.02)
    assert result.length_scale(truth) < 0.5
    # so the "calibrated" robot is far worse than the nominal against the truth
    ev = evaluate_models(nominal, truth, result.robot, None, np.random.default_rng(0),
                         count=100).region("workspace")
    assert ev.model_rms_mm > 10 * ev.nominal_rms_mm


def test_with_a_prismatic_joint_the_scale_is_seen_and_small_errors_are_fixed(p5r_data):
    nominal, truth, _, meas = p5r_data[ErrorPreset.INDUSTRIAL]
    result = identify_paper(nominal, meas)
    assert result.length_scale(truth) == pytest.approx(1.0, abs=1e-3)
    assert result.rms_after_mm < 0.05 * result.rms_before_mm
    ev = evaluate_models(nominal, truth, result.robot, PLATE, np.random.default_rng(0),
                         count=60).region("plate")
    # (the min-norm step keeps weakly seen directions, which amplify the noise)
    assert ev.model_rms_mm < ev.nominal_rms_mm / 10


def test_with_large_errors_one_step_is_not_enough(p5r_data):
    nominal, truth, _, meas = p5r_data[ErrorPreset.PAPER]
    one = identify_paper(nominal, meas)
    # the noise (0.01 mm seat, 0.002 deg joints) leaves ~0.05 mm of difference RMS; one
    # linear step leaves far more, a second step from its result removes most of it
    assert one.rms_after_mm > 0.5
    two = identify_paper(one.robot, meas)
    assert two.rms_after_mm < one.rms_after_mm / 5
    ev_one = evaluate_models(nominal, truth, one.robot, PLATE, np.random.default_rng(0),
                             count=60).region("plate")
    ev_two = evaluate_models(nominal, truth, two.robot, PLATE, np.random.default_rng(0),
                             count=60).region("plate")
    assert ev_one.model_rms_mm > 0.5
    assert ev_two.model_rms_mm < ev_one.model_rms_mm / 5


def test_result_reports_itself(p5r_data):
    nominal, _, _, meas = p5r_data[ErrorPreset.INDUSTRIAL]
    result = identify_paper(nominal, meas)
    full = result.full_correction
    assert full.shape == (5 * 6 + 9,)
    assert np.all(full[5 * 6 + 3:] == 0)  # base untouched
    assert np.allclose(result.robot.parameters() - nominal.parameters(), full)
    assert result.rms_before_mm == pytest.approx(difference_rms(nominal, meas))
    assert "rank" in result.table() and "tool_z" in result.table()
    assert result.singular_values.shape == (result.n_parameters,)


def test_holes_touched_once_give_nothing(p5r_data):
    nominal, _, _, meas = p5r_data[ErrorPreset.INDUSTRIAL]
    first = np.flatnonzero(meas.touch == 1)
    with pytest.raises(UnidentifiableError):
        identify_paper(nominal, meas.subset(first))
    keep = np.setdiff1d(np.arange(len(meas)), np.flatnonzero(
        (meas.placement == "A") & (meas.hole == "4") & (meas.touch > 1)))
    result = identify_paper(nominal, meas.subset(keep))
    assert result.dropped_holes == (("A", "4"),)
    assert result.n_equations == 3 * 4 * 11


def test_the_paper_method_is_far_worse_than_our_nlp(industrial_paper, p5r_data):
    import warnings

    from optcal.identify import identify

    for nominal, truth, _, meas in (industrial_paper, p5r_data[ErrorPreset.PAPER]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            ours = identify(nominal, meas, PLATE).robot
        paper = identify_paper(nominal, meas).robot
        rng = np.random.default_rng(0)
        from optcal.alignment import plate_configurations, region_errors
        q = plate_configurations(truth, PLATE, 60, rng)
        e_ours = region_errors("plate", "", q, nominal, truth, ours)
        e_paper = region_errors("plate", "", q, nominal, truth, paper)
        assert e_ours.model_rms_mm < e_ours.nominal_rms_mm / 20
        assert e_paper.model_rms_mm > 10 * e_ours.model_rms_mm
        # ours keeps the true size (the plate's spacing is the length reference)
        assert length_scale(ours, truth) == pytest.approx(1.0, abs=2e-3)
    # on the all-revolute robot the paper's step shrank it
    nominal, truth, _, meas = industrial_paper
    assert length_scale(identify_paper(nominal, meas).robot, truth) < 0.5
