"""Foundation figures: Pinocchio agreement, CasADi build and evaluation time against a plain
numpy loop (same work, same run), and the command line's start-up time.

Run from the repository root: ``python benchmarks/bench_foundation.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks.harness import Targets, best_time, interleaved, robot_path  # noqa: E402
from optcal.model.kinematics import KinematicModel, mdh_transform, model_for  # noqa: E402
from optcal.model.pinocchio_model import pinocchio_evaluate  # noqa: E402
from optcal.model.robot import load_robot  # noqa: E402
from optcal.model.transforms import pose_matrix  # noqa: E402
from optcal.simulate import random_configurations  # noqa: E402

ROBOTS = ("paper-p5r", "ur5", "industrial6r")
N_EVAL = 10_000
AGREEMENT_MM = 1e-9  # FK and joint Jacobian against Pinocchio: the same numbers
SPEEDUP = 10.0  # CasADi's mapped functions at least this much faster than a numpy loop
STARTUP_RATIO = 4.0  # `optcal --help` at most this many times `python -c pass`


def numpy_fk_jacobian(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centre and d pos / d q for one configuration: a plain numpy loop over the MDH
    rows with the geometric Jacobian from the joint axes (the baseline)."""
    T = pose_matrix(robot.base_xyz, robot.base_rpy)
    axes, points, revolute = [], [], []
    for j, qi in zip(robot.joints, q, strict=True):
        T = T @ mdh_transform(j.alpha, j.a, j.theta, 0.0, 0.0)  # Rx Tx Rz(theta)
        axes.append(T[:3, 2].copy())
        points.append(T[:3, 3].copy())
        if j.is_revolute:
            T = T @ mdh_transform(0.0, 0.0, qi, j.d, j.beta)  # Rz(q) Tz(d) Ry(beta)
        else:
            T = T @ mdh_transform(0.0, 0.0, 0.0, j.d + qi, j.beta)
        revolute.append(j.is_revolute)
    pos = T[:3, :3] @ np.asarray(robot.tool_xyz) + T[:3, 3]
    J = np.empty((3, len(q)))
    for i, (z, o, rev) in enumerate(zip(axes, points, revolute, strict=True)):
        J[:, i] = np.cross(z, pos - o) if rev else z
    return pos, J


def measure() -> dict:
    """The figures: agreement with Pinocchio, CasADi build and evaluation times against a
    numpy loop, start-up times (s, mm)."""
    rng = np.random.default_rng(0)
    print("Pinocchio agreement (1000 seeded random configurations per robot)")
    worst_pos = worst_jac = 0.0
    for name in ROBOTS:
        robot = load_robot(robot_path(name))
        q = random_configurations(robot, 1000, rng)
        model, p = model_for(robot), robot.parameters()
        ref = pinocchio_evaluate(robot, q)
        dpos = float(np.max(np.abs(model.position(q, p) - ref["pos"])))
        djac = float(np.max(np.abs(model.jacobian_q(q, p) - ref["Jq"])))
        worst_pos, worst_jac = max(worst_pos, dpos), max(worst_jac, djac)
        print(f"  {name:13s} position {dpos:.3e} mm   joint Jacobian {djac:.3e}")
    print(f"  max over bundled robots: position {worst_pos:.3e} mm, "
          f"joint Jacobian {worst_jac:.3e}")

    robot = load_robot(robot_path("industrial6r"))
    types = tuple(j.type for j in robot.joints)
    build = best_time(lambda: KinematicModel(types), repeat=3)
    print(f"\nCasADi model build (6R, all functions and Jacobians): {build * 1e3:.1f} ms")

    model, p = KinematicModel(types), robot.parameters()
    q = random_configurations(robot, N_EVAL, rng)
    t0 = time.perf_counter()
    model.position(q, p)
    model.jacobian_q(q, p)
    first = time.perf_counter() - t0
    casadi_time = best_time(lambda: (model.position(q, p), model.jacobian_q(q, p)))
    pos_c, jac_c = model.position(q, p), model.jacobian_q(q, p)

    def numpy_loop():
        out = [numpy_fk_jacobian(robot, qk) for qk in q]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    numpy_time = best_time(numpy_loop, repeat=1)
    pos_n, jac_n = numpy_loop()
    same = max(float(np.max(np.abs(pos_n - pos_c))), float(np.max(np.abs(jac_n - jac_c))))
    print(f"FK + joint Jacobian for {N_EVAL} configurations (industrial6r):")
    print(f"  CasADi mapped functions: {casadi_time * 1e3:.1f} ms "
          f"(first call, building the maps: {first * 1e3:.1f} ms)")
    print(f"  plain numpy Python loop: {numpy_time * 1e3:.1f} ms "
          f"(results agree to {same:.1e})")
    print(f"  speed-up CasADi / numpy loop: {numpy_time / casadi_time:.1f}x")

    python, optcal = interleaved([[sys.executable, "-c", "pass"],
                                  [sys.executable, "-m", "optcal", "--help"]], runs=9)
    print("\nStart-up (median of 9 subprocess runs each, interleaved):")
    print(f"  python -c pass:      {python * 1e3:.0f} ms")
    print(f"  optcal --help:       {optcal * 1e3:.0f} ms  ({optcal / python:.1f}x python -c pass)")
    return {"position_mm": worst_pos, "jacobian": worst_jac, "build_s": build,
            "casadi_s": casadi_time, "numpy_s": numpy_time, "same": same,
            "python_s": python, "optcal_s": optcal}


def judge(f: dict) -> Targets:
    """The targets of the figures ``measure`` returns."""
    targets = Targets("bench_foundation")
    targets.check(f"FK agrees with Pinocchio to {f['position_mm']:.1e} mm, joint Jacobians "
                  f"to {f['jacobian']:.1e} (<= {AGREEMENT_MM:g})",
                  max(f["position_mm"], f["jacobian"]) <= AGREEMENT_MM)
    targets.check(f"CasADi's FK and joint Jacobian agree with the numpy loop to "
                  f"{f['same']:.1e} (<= {AGREEMENT_MM:g})", f["same"] <= AGREEMENT_MM)
    speedup = f["numpy_s"] / f["casadi_s"]
    targets.check(f"CasADi {speedup:.0f}x faster than a numpy loop (>= {SPEEDUP:g}x)",
                  speedup >= SPEEDUP)
    ratio = f["optcal_s"] / f["python_s"]
    targets.check(f"`optcal --help` starts in {ratio:.1f}x `python -c pass` "
                  f"(<= {STARTUP_RATIO:g}x)", ratio <= STARTUP_RATIO)
    return targets


def summary(f: dict) -> str:
    return (f"Forward kinematics agrees with Pinocchio to {f['position_mm']:.1e} mm (joint "
            f"Jacobians {f['jacobian']:.1e}) on 1000 random configurations of each bundled "
            f"robot. The CasADi model of a 6R robot builds in {f['build_s'] * 1e3:.0f} ms; "
            f"position and joint Jacobian of {N_EVAL} industrial6r configurations take "
            f"{f['casadi_s'] * 1e3:.0f} ms, {f['numpy_s'] / f['casadi_s']:.0f}x faster than a "
            f"plain numpy loop doing the same ({f['numpy_s'] * 1e3:.0f} ms, results agree to "
            f"{f['same']:.0e}). `optcal --help` starts in {f['optcal_s'] * 1e3:.0f} ms, "
            f"{f['optcal_s'] / f['python_s']:.1f}x `python -c pass` "
            f"({f['python_s'] * 1e3:.0f} ms; medians of 9).")


def main() -> int:
    figures = measure()
    return judge(figures).finish(summary(figures))


if __name__ == "__main__":
    sys.exit(main())
