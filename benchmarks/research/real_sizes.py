"""The sizes of the ``real`` simulator preset (``optcal.simulate.RealPreset``), measured on the
shared real data with optcal's own fit.

Run from the repository root: ``python benchmarks/research/real_sizes.py`` (about a minute).

Tuning data only: MUKCa ``panda_3`` (all six placements) and IPA UR10 series B; ``panda_6``
and series C are held out for judging and not read here.

- MUKCa panda_3, geometry fitted with the plate pattern (default flags): the residual scale
  (1.4826 MAD per axis), the tail weight (excess kurtosis of the residual components, and the
  Student-t degrees of freedom with that kurtosis, ``nu = 4 + 6 / excess``), and the
  configuration-dependent seating bias: the least-squares coefficient (mm per unit of
  lateral stylus tilt, ``sin tilt``) of the residual on the stylus's lateral direction in the
  plate frame, relative to its hole's mean direction.
- IPA series B, ``--terms compliance,harmonic`` fitted with no prior on the terms: the
  compliances (deg per kN m) and the harmonic amplitudes (deg) identified, their RMS.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import numpy as np  # noqa: E402

IPA = REPO / "datasets" / "ipa_ur10"
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")


def ipa_series_b():
    """(robot, measurements) of IPA series B: tracker points, one set-up, joints in rad."""
    import pandas as pd

    from optcal.files.measurements import measurements_frame, parse_measurements
    from optcal.model.robot import load_robot

    robot = load_robot(IPA / "ur10.yaml")
    table = pd.read_csv(IPA / "Series_B" / "measurements_joint_configurations.csv", sep=";",
                        decimal=",")
    q = table[list(JOINTS)].to_numpy(float)
    xyz = {a: table[f"measurement_{a}"].to_numpy(float) for a in "xyz"}
    frame = measurements_frame(robot, ["B"] * len(q), [""] * len(q), np.arange(1, len(q) + 1),
                               q, extra=xyz).drop(columns=["hole"])
    text = frame.to_csv(index=False, lineterminator="\n")
    return robot, parse_measurements(text, robot, file="series_B.csv", hole_required=False)


def mukca_sizes() -> dict:
    """Residual scale, tail weight and orientation bias of panda_3 after optcal's fit."""
    from mukca import load_robot_data

    from optcal.identify import identify
    from optcal.model.kinematics import model_for

    data = load_robot_data("panda_3")
    result = identify(data.nominal, data.meas, data.plate, validation=False)
    problem, outcome = result.fit_state
    res = problem.residuals(outcome.x)[outcome.weights > 0]
    q = problem.q[outcome.weights > 0]
    comp = res.ravel()
    mad = 1.4826 * float(np.median(np.abs(comp - np.median(comp))))
    z = (comp - comp.mean()) / comp.std()
    excess = float(np.mean(z ** 4) - 3.0)
    robot = result.robot
    T = model_for(robot).pose(q, robot.parameters())
    u = T[:, :3, :3] @ robot.tool_axis_unit()
    pl = problem.meas.placement[problem.rows][outcome.weights > 0]
    hole = problem.meas.hole[problem.rows][outcome.weights > 0]
    lateral = np.zeros_like(u)
    for key in set(zip(pl, hole, strict=True)):
        rows = (pl == key[0]) & (hole == key[1])
        mean = u[rows].mean(axis=0)
        mean /= np.linalg.norm(mean)
        d = u[rows] - mean
        lateral[rows] = d - np.outer(d @ mean, mean)
        res[rows] -= res[rows].mean(axis=0)
    coef = float(np.sum(lateral * res) / np.sum(lateral * lateral))
    explained = 1.0 - float(np.sum((res - coef * lateral) ** 2) / np.sum(res ** 2))
    return {"touches": int(len(res)), "rms_mm": float(np.sqrt(np.mean(np.sum(res ** 2, 1)))),
            "sigma_mm": mad, "std_mm": float(comp.std()), "excess_kurtosis": excess,
            "student_nu": 4.0 + 6.0 / excess if excess > 0 else math.inf,
            "bias_mm_per_sin_tilt": coef, "bias_share_of_variance": explained,
            "tilt_rms_deg": float(np.degrees(np.sqrt(np.mean(np.sum(lateral ** 2, 1)))))}


def ipa_sizes() -> dict:
    """Compliances and harmonic amplitudes fitted on series B without a prior on them."""
    from optcal.identify import identify

    robot, meas = ipa_series_b()
    prior = {f"{k}{j}": 1e3 for k in ("compliance", "hsin", "hcos") for j in range(1, 7)}
    result = identify(robot, meas, None, validation=False, terms=("compliance", "harmonic"),
                      prior=prior)
    est = {p.name: p for p in result.parameters}
    compliance = {n: est[n].calibrated for n in est if n.startswith("compliance")
                  and est[n].status == "identified"}
    harmonic = {}
    for j in range(1, 7):
        s, c = est.get(f"hsin{j}"), est.get(f"hcos{j}")
        if s is not None and c is not None and "identified" in (s.status, c.status):
            harmonic[j] = math.hypot(s.calibrated, c.calibrated)
    units = {n: est[n].unit for n in compliance}
    return {"compliance": compliance, "compliance_unit": units,
            "compliance_rms": float(np.sqrt(np.mean(np.square(list(compliance.values()))))),
            "harmonic_deg": harmonic,
            "harmonic_rms_deg": float(np.sqrt(np.mean(np.square(list(harmonic.values())))) /
                                      math.sqrt(2.0)),
            "residual_mm": result.fit["rms_after_mm"]}


def main() -> int:
    for name, sizes in (("MUKCa panda_3", mukca_sizes()), ("IPA UR10 series B", ipa_sizes())):
        print(name)
        for key, value in sizes.items():
            print(f"  {key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
