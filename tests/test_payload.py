"""The tool's mass identified where the robot file does not give it (optcal.identify.payload)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from optcal.files.measurements import make_measurements
from optcal.identify import identify
from optcal.identify.payload import mass_column
from optcal.model.joint_terms import payload_column, payload_torques
from optcal.model.kinematics import sphere_jacobian, sphere_positions
from optcal.model.robot import load_robot
from optcal.simulate import perturb_robot, perturb_terms, random_configurations, simulate_points
from tests.conftest import robot_path

COMPLIANCE = math.radians(0.002)  # 2 mdeg per N m (a UR10: 0.5), rad/Nm


def compliant(robot, rng, mass):
    """The robot with compliances on every joint and the tool mass ``mass`` kg."""
    robot = perturb_terms(robot, rng, COMPLIANCE, 0.0)
    return replace(robot, tool_mass=mass)


def test_payload_column_matches_finite_differences(rng):
    robot = compliant(load_robot(robot_path("ur5")), rng, 2.0)
    layout = robot.layout(terms=True)
    q = random_configurations(robot, 8, rng)
    _, J = sphere_jacobian(robot, q, robot.parameters(terms=True), layout=layout)
    column = payload_column(layout, J[:, :, :layout.geometric.stop],
                            robot.parameters(terms=True)[layout.term("compliance")],
                            payload_torques(robot, q))
    h = 1e-3
    fd = (sphere_positions(replace(robot, tool_mass=2.0 + h), q)
          - sphere_positions(replace(robot, tool_mass=2.0 - h), q)) / (2 * h)
    assert np.abs(column).max() > 1e-3
    np.testing.assert_allclose(column, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_mass_column_of_a_fit_matches_finite_differences(rng):
    from optcal.identify.options import IdentifyOptions
    from optcal.identify.problem import build_problem

    nominal = compliant(load_robot(robot_path("ur5")), rng, 0.0)
    exp = simulate_points(nominal, rng, poses=40, noise_mm=0.01)
    meas = make_measurements(exp.q_recorded, placement=exp.placement,
                             point=exp.point_measured, touch=exp.touch, robot=nominal)
    problem = build_problem(nominal, meas, None, IdentifyOptions(terms=("compliance",)))
    h = 1e-3
    pos = [build_problem(replace(nominal, tool_mass=m), meas, None, problem.options)
           .probe_points(problem.p0) for m in (h, -h)]
    np.testing.assert_allclose(mass_column(problem, problem.x0), (pos[0] - pos[1]) / (2 * h),
                               rtol=1e-6, atol=1e-9)


def test_an_unknown_tool_mass_is_identified_within_its_uncertainty():
    nominal = replace(load_robot(robot_path("ur5")), tool_mass=0.0)  # the file does not know
    rng = np.random.default_rng(11)
    truth = compliant(perturb_robot(nominal, rng), rng, 3.0)
    exp = simulate_points(truth, rng, poses=400, noise_mm=0.01)
    meas = make_measurements(exp.q_recorded, placement=exp.placement,
                             point=exp.point_measured, touch=exp.touch, robot=nominal)
    result = identify(nominal, meas)
    choice = result.fit["choices"]["payload"]
    mass, sd = choice["payload_mass_kg"], choice["payload_sd_kg"]
    assert 0 < sd < 1.0 and abs(mass - 3.0) < 3 * sd, choice
    assert result.robot.tool_mass == mass
    assert f"payload mass identified: {mass:.3g} kg" in result.table()
    # a robot file that gives the mass: nothing to identify
    known = identify(replace(nominal, tool_mass=3.0), meas)
    assert "payload" not in known.fit.get("choices", {})
