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


SERIES = {"B": "Series_B/measurements_joint_configurations.csv",
          "C": "Series_C/measurements_random_poses.csv"}


def ipa_series(name: str):
    """(robot, measurements) of an IPA series: tracker points, one set-up, joints in rad."""
    import pandas as pd

    from optcal.files.measurements import measurements_frame, parse_measurements
    from optcal.model.robot import load_robot

    robot = load_robot(IPA / "ur10.yaml")
    table = pd.read_csv(IPA / SERIES[name], sep=";", decimal=",")
    q = table[list(JOINTS)].to_numpy(float)
    xyz = {a: table[f"measurement_{a}"].to_numpy(float) for a in "xyz"}
    frame = measurements_frame(robot, [name] * len(q), [""] * len(q), np.arange(1, len(q) + 1),
                               q, extra=xyz).drop(columns=["hole"])
    text = frame.to_csv(index=False, lineterminator="\n")
    return robot, parse_measurements(text, robot, file=f"series_{name}.csv",
                                     hole_required=False)


def mukca_sizes() -> dict:
    """Residual scale, tail weight and orientation bias of panda_3 after optcal's fit."""
    from mukca import load_robot_data

    from optcal.identify import identify
    from optcal.model.kinematics import model_for

    data = load_robot_data("panda_3")
    result = identify(data.nominal, data.meas, data.plate, validation=False)
    problem, outcome = result.fit_state
    every = problem.residuals(outcome.x)  # the excluded rows too: the tails
    z_all = every.ravel() / every.ravel().std()
    excess_all = float(np.mean(z_all ** 4) - 3.0)
    res = every[outcome.weights > 0]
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
    B, *_ = np.linalg.lstsq(lateral, res, rcond=None)  # any linear map of the tilt (world)
    general = 1.0 - float(np.sum((res - lateral @ B) ** 2) / np.sum(res ** 2))
    terms = identify(data.nominal, data.meas, data.plate, validation=False,
                     terms=("harmonic",) if not data.nominal.has_inertials
                     else ("compliance", "harmonic"))
    t_problem, t_outcome = terms.fit_state
    t_res = t_problem.residuals(t_outcome.x).ravel()
    t_mad = 1.4826 * float(np.median(np.abs(t_res - np.median(t_res))))
    explained = 1.0 - float(np.sum((res - coef * lateral) ** 2) / np.sum(res ** 2))
    return {"touches": int(len(every)), "excluded": int(np.sum(outcome.weights == 0)),
            "excess_kurtosis_all_rows": excess_all,
            "student_nu_all_rows": 4.0 + 6.0 / excess_all if excess_all > 0 else math.inf,
            "rms_mm": float(np.sqrt(np.mean(np.sum(res ** 2, 1)))),
            "sigma_mm": mad, "std_mm": float(comp.std()), "excess_kurtosis": excess,
            "student_nu": 4.0 + 6.0 / excess if excess > 0 else math.inf,
            "sigma_with_terms_mm": t_mad, "terms_prior_scales": {
                k: (v["sigma"], v["unit"]) for k, v in terms.fit["prior_scales"].items()},
            "geometry_prior_scales": {k: (v["sigma"], v["unit"])
                                      for k, v in result.fit["prior_scales"].items()},
            "bias_general_share_of_variance": general,
            "bias_general_map_norm_mm": float(np.linalg.norm(B, 2)),
            "bias_mm_per_sin_tilt": coef, "bias_share_of_variance": explained,
            "tilt_rms_deg": float(np.degrees(np.sqrt(np.mean(np.sum(lateral ** 2, 1)))))}


def ipa_sizes() -> dict:
    """Compliances and harmonic amplitudes fitted on series B without a prior on them."""
    from optcal.identify import identify

    robot, meas = ipa_series("B")
    prior = {f"{k}{j}": 1e3 for k in ("compliance", "hsin", "hcos") for j in range(1, 7)}
    result = identify(robot, meas, None, validation=False, terms=("compliance", "harmonic"),
                      prior=prior)
    est = {p.name: p for p in result.parameters}
    problem, outcome = result.fit_state
    every = problem.residuals(outcome.x).ravel()
    z = every / every.std()
    excess = float(np.mean(z ** 4) - 3.0)
    used = problem.residuals(outcome.x)[outcome.weights > 0].ravel()
    excess_used = float(np.mean((used / used.std()) ** 4) - 3.0)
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
            "residual_mm": result.fit["rms_after_mm"],
            "residual_sigma_mm": result.fit["robust_sigma_mm"],
            "excess_kurtosis_all_rows": excess, "excess_kurtosis_used_rows": excess_used,
            "student_nu_used_rows": 4.0 + 6.0 / excess_used if excess_used > 0 else math.inf,
            "evidence_scales": evidence_scales(robot, meas)}


def evidence_scales(robot, meas) -> dict:
    """The prior scales the default fit (class ``evidence``) estimates on series B with
    ``terms=compliance,harmonic``."""
    from optcal.identify import identify

    result = identify(robot, meas, None, validation=False, terms=("compliance", "harmonic"))
    return {k: (v["sigma"], v["unit"], v["why"]) for k, v in result.fit["prior_scales"].items()}


def main() -> int:
    for name, sizes in (("MUKCa panda_3", mukca_sizes()), ("IPA UR10 series B", ipa_sizes())):
        print(name)
        for key, value in sizes.items():
            print(f"  {key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
