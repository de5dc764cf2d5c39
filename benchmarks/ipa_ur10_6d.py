"""The shared IPA UR10 series with the T-Mac's orientations (6D rows): a model fitted on one
series with its orientations, scored on the other.

Run from the repository root: ``python benchmarks/ipa_ur10_6d.py [--quick]``.

Each series (``datasets/ipa_ur10``) is read by ``optcal import-points --layout ipa`` (its
stale repeats left out) and fitted with ``identify``'s default flags (``--quick``: geometry
only), once with the orientations (every row weighted by the tracker's own 1-sigma columns)
and once from the positions alone. Scored on the other series:

- positions: the RMS distance between the model's tool point and the tracker's after the
  best rigid fit of that series' points alone (as ``benchmarks/ipa_ur10.py`` scores);
- orientation: the RMS angle between the model's target frame (its flange turned by the
  target rotation fitted with the model) and the measured one, after fitting only the
  tracker's rotation on that series (a constant rotation).

Targets: fitted on B with orientations, the positions on C no worse than the positions-only
fit (<= 1.0x + 2 um) and the orientation of C predicted within 0.10 deg RMS; the same fitted
on C, scored on B. The nominal's figures (its target rotation fitted on the series itself)
are printed alongside, and the Euler conventions the IPA angles could be in are ranked (the
tracker's rotation from the points, the target rotation fitted): XYZ should stand out.
Exit 1 when a target is missed.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import argparse
import os
import time
import warnings
from functools import cache

import numpy as np

from optcal.files.instrument_exports import import_points
from optcal.files.measurements import Measurements, parse_measurements
from optcal.model.joint_terms import effective_joints
from optcal.model.kinematics import model_for, sphere_positions
from optcal.model.robot import Robot, load_robot
from optcal.model.transforms import euler_xyz_matrix, kabsch
from optcal.observations.instrument_poses import project_rotation, rotation_residual_deg

IPA = REPO / "datasets" / "ipa_ur10"
SERIES = {"B": IPA / "Series_B" / "measurements_joint_configurations.csv",
          "C": IPA / "Series_C" / "measurements_random_poses.csv"}
POSITION_MARGIN_MM = 0.002  # 6D positions <= positions-only x 1.0 + this
ORIENTATION_TARGET_DEG = 0.10
CONVENTIONS = ("XYZ", "ZYX", "xyz", "zyx", "ZXY", "YZX", "XZY", "YXZ", "ZYZ", "XYX")


@cache
def nominal() -> Robot:
    return load_robot(IPA / "ur10.yaml")


@cache
def series(name: str) -> tuple[Measurements, list[dict]]:
    """(the series as 6D rows, the rows import-points left out)."""
    imported = import_points(SERIES[name].read_text(), str(SERIES[name]), layout="ipa",
                             placement=name)
    meas = parse_measurements(imported.csv_text(), nominal(), file=f"series {name}")
    return meas, imported.left_out


def flange_rotations(model: Robot, q: np.ndarray) -> np.ndarray:
    return model_for(model).pose(effective_joints(model, q), model.parameters())[:, :3, :3]


def position_rms(model: Robot, name: str) -> float:
    """The positions' figure on a series (mm): RMS after the best rigid fit of its points."""
    meas, _ = series(name)
    pos = sphere_positions(model, meas.q)
    R, t = kabsch(meas.point, pos)
    return float(np.sqrt(np.mean(np.sum((pos - (meas.point @ R.T + t)) ** 2, axis=1))))


def orientation_rms(model: Robot, W: np.ndarray | None, name: str) -> float:
    """The orientation figure on a series (deg): with the target rotation W (flange to
    target; None: fitted on the series too, the tracker's rotation from its points), after
    fitting the tracker's rotation alone on the series."""
    meas, _ = series(name)
    RF = flange_rotations(model, meas.q)
    if W is None:
        A, _ = kabsch(meas.point, sphere_positions(model, meas.q))
        Wt = project_rotation(np.einsum("nji,njk->ik", A @ meas.rotation, RF))  # R_F ~ A R_m W^T
        predicted = A @ meas.rotation @ Wt
        return float(np.sqrt(np.mean(rotation_residual_deg(predicted, RF) ** 2)))
    target = RF @ W  # the model's target frame in the world
    A = project_rotation(np.einsum("nij,nkj->ik", target, meas.rotation))  # target ~ A R_m
    return float(np.sqrt(np.mean(rotation_residual_deg(A @ meas.rotation, target) ** 2)))


def conventions() -> list[tuple[float, str]]:
    """(RMS deg, sequence) of the IPA angles read in each Euler sequence, on the nominal with
    the tracker's rotation from series C's points and the target rotation fitted, best
    first."""
    from scipy.spatial.transform import Rotation

    meas, _ = series("C")
    angles = np.degrees(_xyz_angles(meas.rotation))
    RF = flange_rotations(nominal(), meas.q)
    A, _ = kabsch(meas.point, sphere_positions(nominal(), meas.q))
    out = []
    for seq in CONVENTIONS:
        Rm = Rotation.from_euler(seq, angles, degrees=True).as_matrix()
        Wt = project_rotation(np.einsum("nji,njk->ik", A @ Rm, RF))
        out.append((float(np.sqrt(np.mean(rotation_residual_deg(A @ Rm @ Wt, RF) ** 2))), seq))
    return sorted(out)


def _xyz_angles(R: np.ndarray) -> np.ndarray:
    from optcal.model.transforms import rotation_to_euler_xyz

    return rotation_to_euler_xyz(R)


def fitted_target(result) -> np.ndarray:
    """The target rotation (flange to target) a 6D fit found."""
    rx = result.fit["orientation"]["target_rotation"][0]["target_rotation_rxyz_deg"]
    return euler_xyz_matrix(np.radians(rx))


def run(quick: bool) -> tuple[dict, list[tuple[str, bool]]]:
    from optcal.identify import identify
    from optcal.identify.orientation import without_orientations

    robot = nominal()
    options = {"terms": ()} if quick else {}
    figures: dict = {"nominal": {}}
    for name in SERIES:
        meas, left = series(name)
        print(f"series {name}: {len(meas)} rows imported; left out: "
              + (", ".join(f"line {e['line']} ({e['reason'].split(':')[0]})" for e in left)
                 or "none"))
        figures["nominal"][name] = {"position_mm": position_rms(robot, name),
                                    "orientation_deg": orientation_rms(robot, None, name)}
    ranked = conventions()
    print("IPA angles read as (tracker rotation from the points, target rotation fitted, "
          "nominal, series C): " + ", ".join(f"{s} {v:.3f} deg" for v, s in ranked[:4]))
    figures["conventions"] = ranked
    for fitted, other in (("B", "C"), ("C", "B")):
        meas, _ = series(fitted)
        start = time.perf_counter()
        six = identify(robot, meas, validation=False, **options)
        t6 = time.perf_counter() - start
        start = time.perf_counter()
        three = identify(robot, without_orientations(meas), validation=False, **options)
        t3 = time.perf_counter() - start
        o = six.fit["orientation"]
        entry = {"other": other,
                 "position_6d_mm": position_rms(six.robot, other),
                 "position_3d_mm": position_rms(three.robot, other),
                 "orientation_6d_deg": orientation_rms(six.robot, fitted_target(six), other),
                 "orientation_fitted_deg": o["orientation_rms_after_deg"],
                 "weighting": o["weighting"]["source"],
                 "only_with_orientation": o["adds"]["identifiable_only_with_orientation"],
                 "converged": bool(six.success and three.success),
                 "seconds": (t6, t3)}
        figures[fitted] = entry
        nom = figures["nominal"][other]
        print(f"fitted on {fitted}, scored on {other}: positions {entry['position_6d_mm']:.4f} "
              f"mm with orientations, {entry['position_3d_mm']:.4f} mm positions only "
              f"(nominal {nom['position_mm']:.4f}); orientation {entry['orientation_6d_deg']:.4f}"
              f" deg (nominal, its target rotation fitted on {other} itself: "
              f"{nom['orientation_deg']:.4f}; fitted on {fitted}: "
              f"{entry['orientation_fitted_deg']:.4f}); weighting {entry['weighting']}; "
              f"identifiable only with orientations: "
              f"{', '.join(entry['only_with_orientation']) or 'none'}; {t6:.1f} s / {t3:.1f} s")
    return figures, check(figures)


def check(figures: dict) -> list[tuple[str, bool]]:
    """The targets, (text with the figures, met)."""
    out = []
    for fitted in ("B", "C"):
        e = figures[fitted]
        limit = e["position_3d_mm"] + POSITION_MARGIN_MM
        out.append((f"fitted on {fitted} with orientations: positions on {e['other']} "
                    f"{e['position_6d_mm']:.4f} mm <= positions-only {e['position_3d_mm']:.4f}"
                    f" mm + 2 um", e["position_6d_mm"] <= limit))
        out.append((f"fitted on {fitted}: orientation of {e['other']} predicted "
                    f"{e['orientation_6d_deg']:.4f} deg RMS <= {ORIENTATION_TARGET_DEG} deg",
                    e["orientation_6d_deg"] <= ORIENTATION_TARGET_DEG))
        out.append((f"fitted on {fitted}: converged", bool(e["converged"])))
    best = figures.get("conventions")
    if best:
        out.append((f"the IPA angles read best as XYZ ({best[0][1]} {best[0][0]:.3f} deg, next "
                    f"{best[1][1]} {best[1][0]:.3f} deg)", best[0][1] == "XYZ"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="geometry-only fits")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    warnings.simplefilter("ignore")
    print(f"load average {os.getloadavg()[0]:.2f}")
    figures, checks = run(args.quick)
    from benchmarks.harness import Targets

    flags = "geometry-only (--quick)" if args.quick else "default flags"
    return Targets("ipa_ur10_6d").extend(checks).finish(
        f"Real 6D laser-tracker data (the shared IPA UR10 with the T-Mac's orientations), "
        f"optcal with {flags} fitted on one series with orientations and scored on the "
        "other: " + "; ".join(
            f"fitted on {f}: positions {figures[f]['position_6d_mm']:.3f} mm on "
            f"{figures[f]['other']} (positions only {figures[f]['position_3d_mm']:.3f}, "
            f"nominal {figures['nominal'][figures[f]['other']]['position_mm']:.3f}), "
            f"orientation {figures[f]['orientation_6d_deg']:.3f} deg (nominal "
            f"{figures['nominal'][figures[f]['other']]['orientation_deg']:.3f})"
            for f in ("B", "C")) + ".")


if __name__ == "__main__":
    sys.exit(main())
