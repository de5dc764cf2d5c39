"""Robot programs benchmark: the touch programs read back, and compensated programs.

Run from the repository root: ``python benchmarks/bench_programs.py`` (``--quick``: plans of
30 candidates per hole and one random plan, about 3x faster). Everything goes through the
command line, as a user runs it:

1. ``optcal plan`` once per robot (ur5 for URScript, industrial6r for KRL and RAPID);
2. program round trip: ``optcal program`` in every format; every joint target parsed back
   must be the plan's touch within 1e-6 deg, and the approach 20 mm back along the stylus
   within 0.05 mm (same flange orientation, within the limits);
3. program compensation: ``optcal compensate`` on each touch program and on the sample
   programs of tests/data/programs (joint and Cartesian targets of every notation), against
   ``optcal compensate`` on a CSV of the same joint values (the Cartesian targets' joints as
   the controller picks them on the nominal): joint targets within 1e-9 deg, Cartesian
   targets the nominal's TCP pose at the CSV's joints within 1e-9 mm and 1e-9 deg, and
   every byte outside the targets' numbers identical.

Speed is printed against ``optcal compensate`` on the CSV of the same joints, timed in the
same run. Exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks.harness import DATA, PLATE_PATH, ROOT, Targets, run_optcal  # noqa: E402
from optcal.compensate import base_frame_parameters  # noqa: E402
from optcal.files.measurements import load_measurements, measurements_frame, write_table  # noqa: E402
from optcal.model.kinematics import model_for  # noqa: E402
from optcal.model.robot import load_robot, save_robot  # noqa: E402
from optcal.programs import dialect_for, read_program  # noqa: E402
from optcal.programs.common import Language, TargetKind  # noqa: E402
from optcal.programs.compensation import compensate_program, tcp_frame  # noqa: E402
from optcal.programs.touches import approach_configurations  # noqa: E402
from optcal.simulate import perturb_robot  # noqa: E402

ROBOTS = DATA / "robots"
PLATE = PLATE_PATH
SAMPLES = ROOT / "tests" / "data" / "programs"
FORMATS = [("ur5", Language.URSCRIPT, ".script"), ("industrial6r", Language.KRL, ".src"),
           ("industrial6r", Language.RAPID, ".mod")]
SAMPLE_ROBOTS = {"pick_place.script": "ur5", "palletize.src": "industrial6r",
                 "palletize.dat": "industrial6r", "MainModule.mod": "industrial6r",
                 "WELD.prg": "industrial6r"}
ROUND_TRIP_DEG, APPROACH_MM = 1e-6, 0.05
SAME_DEG, SAME_MM = 1e-9, 1e-9


class CommandFailed(Exception):
    pass


def optcal(*args) -> float:
    """Run the command line; returns its wall time (s). CommandFailed with its message."""
    seconds, done = run_optcal(*args)
    if done.returncode != 0:
        raise CommandFailed(done.stderr.strip())
    return seconds


def reachable_approaches(name: str, plan: Path) -> str:
    """How many of the plan's approaches are reachable, at 20 mm and shorter."""
    robot = load_robot(ROBOTS / f"{name}.yaml")
    q = load_measurements(plan, robot).q
    counts = [f"{int(approach_configurations(robot, q, mm).reachable.sum())} of {len(q)} at "
              f"{mm} mm" for mm in (20, 15, 10, 5)]
    return ", ".join(counts)


def outside_numbers(program) -> list[str]:
    spans = sorted((n.start, n.end) for t in program.targets for n in t.fields.values())
    pieces, pos = [], 0
    for a, b in spans:
        pieces.append(program.text[pos:a])
        pos = b
    return pieces + [program.text[pos:]]


def round_trip(work: Path, name: str, language: Language, suffix: str, plan: Path) -> dict:
    robot = load_robot(ROBOTS / f"{name}.yaml")
    out = work / f"touches_{name}{suffix}"
    seconds = optcal("program", plan, ROBOTS / f"{name}.yaml", "--format", language.value,
                     "--out", out)
    measured = load_measurements(plan, robot)
    dialect = dialect_for(language)
    q = np.array([dialect.joints(t) for t in read_program(out).targets])
    approach, touch, back = q[0::3], q[1::3], q[2::3]
    model, p = model_for(robot), robot.parameters()
    T_touch = model.pose(touch, p)
    stylus = T_touch[:, :3, :3] @ robot.tool_axis_unit()
    expected = model.position(touch, p) - 20.0 * stylus
    lo, hi = robot.joint_limits()
    return {"program": out, "seconds": seconds, "touches": len(measured),
            "count_ok": len(q) == 3 * len(measured) and np.array_equal(approach, back),
            "touch_deg": float(np.degrees(np.abs(touch - measured.q)).max()),
            "approach_mm": float(np.linalg.norm(model.position(approach, p) - expected,
                                                axis=1).max()),
            "flange_diff": float(np.abs(model.pose(approach, p)[:, :3, :3]
                                        - T_touch[:, :3, :3]).max()),
            "within": bool(np.all((approach >= lo) & (approach <= hi)))}


def compensation(work: Path, program_path: Path, name: str, calibrated: Path) -> dict:
    """``optcal compensate`` on the program and on a CSV of the same joints, compared."""
    nominal = load_robot(ROBOTS / f"{name}.yaml")
    old = read_program(program_path)
    out = work / f"compensated_{program_path.name}"
    seconds = optcal("compensate", calibrated, ROBOTS / f"{name}.yaml", program_path,
                     "--out", out)
    new = read_program(out)
    # the joints of every target as the controller takes them on the nominal model
    q = compensate_program(load_robot(calibrated), nominal, old).q_before
    # the CSV in radians (the same robots with units: {angle: rad}), so that it holds the
    # very same joint values: a degree value does not always read back as the same radians
    in_rad = {}
    for key, path in (("nominal", ROBOTS / f"{name}.yaml"), ("calibrated", calibrated)):
        in_rad[key] = work / f"{key}_{name}_rad.yaml"
        robot = load_robot(path)
        save_robot(replace(robot, angle_unit="rad"), in_rad[key])
    nominal_rad = load_robot(in_rad["nominal"])
    table = measurements_frame(nominal_rad, ["A"] * len(q), ["1"] * len(q),
                               range(1, len(q) + 1), q)
    csv, commands = work / f"targets_{out.stem}.csv", work / f"commands_{out.stem}.csv"
    write_table(table, csv)
    if not np.array_equal(load_measurements(csv, nominal_rad).q, q):
        raise CommandFailed("the CSV does not hold the program's joint values")
    baseline = optcal("compensate", in_rad["calibrated"], in_rad["nominal"], csv, "--out",
                      commands)
    q_cmd = load_measurements(commands, nominal_rad).q
    dialect = dialect_for(old.language)
    model, p = model_for(nominal), base_frame_parameters(nominal)
    T_ft = tcp_frame(nominal)
    joint_deg, pose_mm, pose_deg, kinds = 0.0, 0.0, 0.0, {"joint": 0, "cartesian": 0}
    from scipy.spatial.transform import Rotation

    for k, target in enumerate(new.targets):
        kinds[target.kind.value] += 1
        if target.kind is TargetKind.JOINT:
            joint_deg = max(joint_deg, float(np.degrees(np.abs(dialect.joints(target)
                                                               - q_cmd[k])).max()))
        else:
            T_cmd = model.pose(q_cmd[k][None], p)[0] @ T_ft
            T_new = dialect.pose(target)
            pose_mm = max(pose_mm, float(np.linalg.norm(T_new[:3, 3] - T_cmd[:3, 3])))
            pose_deg = max(pose_deg, float(np.degrees(Rotation.from_matrix(
                T_new[:3, :3].T @ T_cmd[:3, :3]).magnitude())))
    moved = float(np.degrees(np.abs(q_cmd - q)).max(axis=1).min())
    return {"name": program_path.name, "seconds": seconds, "baseline": baseline,
            "targets": len(new.targets), "kinds": kinds, "joint_deg": joint_deg,
            "pose_mm": pose_mm, "pose_deg": pose_deg, "least_moved_deg": moved,
            "identical_outside": outside_numbers(old) == outside_numbers(new)
            and old.encoding == new.encoding and len(old.targets) == len(new.targets)}


def summary(trips: list[dict], comps: list[dict], failed: list[str],
            args: argparse.Namespace) -> str:
    """The results file's paragraph from the round trips and compensations measured."""
    plans = f"`optcal plan` seed {args.seed}" + (", --quick plans" if args.quick else "")
    refused = (f"; refused for {', '.join(failed)}: approaches 20 mm back out of reach"
               if failed else "")
    if trips:
        first = (f"The touch programs of `optcal program` ({len(trips)} of {len(FORMATS)} "
                 f"formats written on the plans of {plans}{refused}) read back to the plan's "
                 f"joints within "
                 f"{max(r['touch_deg'] for r in trips):.2g} deg (target {ROUND_TRIP_DEG:g}), "
                 f"the approaches within {max(r['approach_mm'] for r in trips):.2g} mm of 20 mm "
                 f"back along the stylus (target {APPROACH_MM:g} mm).")
    else:
        first = f"No touch program could be written ({plans}{refused})."
    joints = sum(r["kinds"]["joint"] for r in comps)
    cartesian = sum(r["kinds"]["cartesian"] for r in comps)
    seconds = [r["seconds"] for r in comps]
    return (f"{first} `optcal compensate` on {len(comps)} programs (the touch programs and the "
            f"sample programs; {joints} joint and {cartesian} Cartesian targets) moved the "
            f"joint targets as `optcal compensate` on a CSV of the same joints to within "
            f"{max(r['joint_deg'] for r in comps):.2g} deg and the Cartesian targets to the "
            f"nominal's pose at those joints within {max(r['pose_mm'] for r in comps):.2g} mm "
            f"and {max(r['pose_deg'] for r in comps):.2g} deg, every other byte identical in "
            f"{sum(r['identical_outside'] for r in comps)} of {len(comps)}; it took "
            f"{min(seconds):.2f}-{max(seconds):.2f} s end to end, a median "
            f"{np.median([r['seconds'] / r['baseline'] for r in comps]):.2f}x the CSV's time.")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="small plans (--candidates 30 --random-plans 1)")
    parser.add_argument("--seed", type=int, default=0, help="optcal plan --seed (default 0)")
    args = parser.parse_args(argv)
    targets, trips, comps, failed = Targets("bench_programs"), [], [], []
    with tempfile.TemporaryDirectory(prefix="bench_programs_") as tmp:
        work = Path(tmp)
        plans, calibrated = {}, {}
        for name in ("ur5", "industrial6r"):
            plans[name] = work / f"plan_{name}.csv"
            extra = ["--candidates", "30", "--random-plans", "1"] if args.quick else []
            seconds = optcal("plan", ROBOTS / f"{name}.yaml", PLATE, "--out", plans[name],
                             "--seed", str(args.seed), *extra)
            print(f"optcal plan {name}: {seconds:.1f} s")
            calibrated[name] = work / f"calibrated_{name}.yaml"
            nominal = load_robot(ROBOTS / f"{name}.yaml")
            save_robot(perturb_robot(nominal, np.random.default_rng(1)), calibrated[name])
        print("\nprogram round trip (targets: touch 1e-6 deg, approach 20 mm within 0.05 mm)")
        programs = []
        for name, language, suffix in FORMATS:
            try:
                r = round_trip(work, name, language, suffix, plans[name])
            except CommandFailed as exc:
                reach = reachable_approaches(name, plans[name])
                failed.append(f"{language.value} ({name})")
                targets.check(f"round trip {language.value} ({name}): `optcal program` "
                              f"refused the plan, its approaches reachable: {reach}", False)
                print(f"  {language.value:8s} {name:13s} MISS: {exc}\n  {'':22s} the plan's "
                      f"approaches reachable: {reach} (the planner should avoid the others)")
                continue
            programs.append((r["program"], name))
            ok = (r["count_ok"] and r["touch_deg"] <= ROUND_TRIP_DEG
                  and r["approach_mm"] <= APPROACH_MM and r["within"]
                  and r["flange_diff"] < 1e-6)
            trips.append(r)
            targets.check(f"round trip {language.value} ({name}, {r['touches']} touches): "
                          f"touch {r['touch_deg']:.1e} deg (<= {ROUND_TRIP_DEG:g}), approach "
                          f"{r['approach_mm']:.1e} mm (<= {APPROACH_MM:g}), within limits "
                          f"{r['within']}", ok)
            print(f"  {language.value:8s} {name:13s} {r['touches']} touches, "
                  f"{3 * r['touches']} targets: touch {r['touch_deg']:.1e} deg, approach "
                  f"{r['approach_mm']:.1e} mm, flange {r['flange_diff']:.0e}, within limits "
                  f"{r['within']}  ({r['seconds']:.1f} s)  {'ok' if ok else 'MISS'}")
        print("\nprogram compensation against optcal compensate on the same joints "
              "(1e-9 deg, 1e-9 mm; bytes outside the targets identical)")
        programs += [(SAMPLES / f, n) for f, n in SAMPLE_ROBOTS.items()]
        ratios = []
        for path, name in programs:
            r = compensation(work, path, name, calibrated[name])
            ok = (r["joint_deg"] <= SAME_DEG and r["pose_mm"] <= SAME_MM
                  and r["pose_deg"] <= SAME_DEG and r["identical_outside"]
                  and r["least_moved_deg"] > 1e-4)
            comps.append(r)
            targets.check(f"compensation {r['name']}: joints {r['joint_deg']:.1e} deg, poses "
                          f"{r['pose_mm']:.1e} mm {r['pose_deg']:.1e} deg (<= {SAME_DEG:g}), "
                          f"outside identical {r['identical_outside']}", ok)
            ratios.append(r["seconds"] / r["baseline"])
            print(f"  {r['name']:22s} {r['kinds']['joint']:3d} joint, "
                  f"{r['kinds']['cartesian']:2d} Cartesian targets: joints {r['joint_deg']:.1e}"
                  f" deg, poses {r['pose_mm']:.1e} mm {r['pose_deg']:.1e} deg, outside "
                  f"identical {r['identical_outside']}, least moved {r['least_moved_deg']:.3f}"
                  f" deg; {r['seconds']:.2f} s ({r['seconds'] / r['baseline']:.2f}x the CSV's "
                  f"{r['baseline']:.2f} s)  {'ok' if ok else 'MISS'}")
        print(f"\nprogram compensation time / CSV compensation time: median "
              f"{np.median(ratios):.2f}x (the program adds parsing and, for Cartesian "
              "targets, the controller's inverse kinematics)")
    return targets.finish(summary(trips, comps, failed, args))


if __name__ == "__main__":
    sys.exit(main())
