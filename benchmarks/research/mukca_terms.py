"""What makes a calibration of a real Panda hold on held-out placements? (MUKCa data)

Run from the repository root: ``python benchmarks/research/mukca_terms.py [--quick]``
(needs ``pip install example-robot-data`` for the link inertials; about 5 min on 2 cores).

Tuning rule: every choice is made on panda_3 (6 placements); panda_6 (3 placements) is held
out and only reported, last, with the very same options (section 6).

Sections:
0. checks: the numpy MDH of ``mukca_model`` against optcal's forward kinematics; the Panda
   of example-robot-data against the shared URDF (same kinematics to the hand);
1. the options (geometric priors, joint compliance under gravity, first-harmonic joint
   errors, loss) on the three protocols of ``benchmarks/mukca.py``, ratios to the authors'
   URDF; panda_3 has no recorded training placement: (a*) fits on ``frontcenter``, where
   their URDF scores best (0.151 mm, distance error 0.001 mm: presumably theirs), and
   compares on the other five;
2. the data: per-placement fit residual RMS, the largest residuals (outliers?), and the
   floor (the consistency of a model fitted on the very placement it is scored on);
3. which parameters the touches inform (posterior std / prior std);
4. the identified non-geometric terms (values and standard deviations);
5. choosing the terms by validation: leave-one-placement-out inside the training set
   (with 2 or more training placements) or k-fold over touches (one placement);
6. panda_6, held out: the same tables;
7. post hoc (chosen AFTER panda_6 was seen, so not a clean hold-out on either robot): the
   compliance of joints 3 and 4 only (joint 2's coefficient changes sign between the robots
   and placements, joint 3's does not), the harmonics with the tighter prior alone, a tight
   arm prior with a wide tool prior (panda_6's ball is 7 mm off the nominal tool), the
   compliance fitted on all of panda_3 as a robot-type prior; per-placement compliance
   estimates.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mukca_model as M  # noqa: E402
import numpy as np  # noqa: E402
from mukca_model import Terms, mukca  # noqa: E402

DEG = math.radians
GEO = {"sigma_length": 0.5, "sigma_angle": DEG(0.2)}  # the geometric prior chosen (sec. 1)
ALL = tuple(range(7))
C234 = (1, 2, 3)  # 0-based: joints 2, 3, 4
INFERRED_TRAINING = {"panda_3": ("frontcenter",), "panda_6": None}


def options(quick: bool) -> list[tuple[str, Terms, dict]]:
    out: list[tuple[str, Terms, dict]] = [("ML (no prior)", Terms(), {}),
                                          ("ML, Huber loss", Terms(), {"loss": "huber"})]
    for length in (0.1, 0.5, 2.0):
        for angle in (0.05, 0.2, 1.0):
            if quick and (length, angle) != (0.5, 0.2):
                continue
            out.append((f"MAP {length:g} mm / {angle:g} deg",
                        Terms(sigma_length=length, sigma_angle=DEG(angle)), {}))
    out += [
        ("MAP + C all", Terms(**GEO, compliance=ALL, sigma_compliance=1e-4), {}),
        ("MAP + C all + payload", Terms(**GEO, compliance=ALL, sigma_compliance=1e-4,
                                        payload=True), {}),
        ("MAP + C all, sc 1e-5", Terms(**GEO, compliance=ALL, sigma_compliance=1e-5), {}),
        ("MAP + C all, sc 1e-3", Terms(**GEO, compliance=ALL, sigma_compliance=1e-3), {}),
        ("MAP + C234", Terms(**GEO, compliance=C234, sigma_compliance=1e-4), {}),
        ("MAP + C2", Terms(**GEO, compliance=(1,), sigma_compliance=1e-4), {}),
        ("ML + C234", Terms(compliance=C234, sigma_compliance=1e-4), {}),
        ("MAP + H all, sh 0.05", Terms(**GEO, harmonic=ALL, sigma_harmonic=DEG(0.05)), {}),
        ("MAP + H2", Terms(**GEO, harmonic=(1,), sigma_harmonic=DEG(0.05)), {}),
        ("MAP + C234 + H all, sh 0.01", Terms(**GEO, compliance=C234, harmonic=ALL,
                                              sigma_harmonic=DEG(0.01)), {}),
        ("MAP + C234 + H all, sh 0.05", Terms(**GEO, compliance=C234, harmonic=ALL,
                                              sigma_harmonic=DEG(0.05)), {}),
        ("MAP + C234 + H all 0.01, Huber", Terms(**GEO, compliance=C234, harmonic=ALL,
                                                 sigma_harmonic=DEG(0.01)),
         {"loss": "huber"}),
    ]
    if quick:
        out = [o for o in out if "sc 1e" not in o[0] and "Huber" not in o[0]]
    return out


# --------------------------------------------------------------------- section 1
HEADER = (f"{'option':32s} {'(a)':>6s} {'x':>5s} {'(b)':>6s} {'x':>5s} {'(c) mean':>8s} "
          f"{'x':>5s} {'worst':>6s} {'x':>5s} {'(b) x held':>10s} | {'dist (b)':>8s} "
          f"{'dist (c)':>8s}  time")


def row(label: str, res: mukca.ProtocolResult, data: mukca.RobotData, seconds: float) -> str:
    s = mukca.summarise(res, data)
    ref = mukca.authors_reference(data)
    ref_all = mukca.mean_figures(list(ref.values())).consistency
    a = "   n/a    " if s.a is None else f"{s.a:6.3f} {s.ratio_a:4.2f}x"
    dist_b = mukca.mean_figures(list(res.b.values())).distance
    return (f"{label:32s} {a} {s.b:6.3f} {s.ratio_b:4.2f}x {s.c_mean:8.3f} {s.ratio_c:4.2f}x "
            f"{s.c_worst:6.3f} {s.c_worst / ref_all:4.2f}x {s.ratio_b_held:9.2f}x | {dist_b:8.3f} "
            f"{res.c_mean().distance:8.3f}  {seconds:4.1f} s")


def options_table(data: mukca.RobotData, quick: bool) -> None:
    ref = mukca.authors_reference(data)
    ref_all = mukca.mean_figures(list(ref.values()))
    training = INFERRED_TRAINING[data.name]
    where = "authors' protocol" if training is None else \
        f"(a*) fitted on {', '.join(training)} (inferred)"
    print(f"\n-- {data.name}: consistency mm on held-out placements, ratio x to the authors' "
          f"URDF; (a) {where}; (b) all but one; (c) one placement, scored on the others")
    print(f"   authors' URDF: every placement {ref_all.consistency:.3f} / distance "
          f"{ref_all.distance:.3f} mm; " + ", ".join(f"{p} {f.consistency:.3f}"
                                                     for p, f in ref.items()))
    print(HEADER)
    t = time.perf_counter()
    res = mukca.run_protocols(data, mukca.optcal_fit(data), training=training)
    print(row("optcal identify (today)", res, data, time.perf_counter() - t))
    for label, terms, extra in options(quick):
        t = time.perf_counter()
        res = mukca.run_protocols(data, M.fit_function(data, terms, **extra),
                                  training=training)
        print(row(label, res, data, time.perf_counter() - t))


# --------------------------------------------------------------------- section 2
def data_table(data: mukca.RobotData) -> None:
    print(f"\n-- {data.name}: fit residuals (3D RMS per touch, mm), the largest residuals, and "
          "the floor (fitted and scored on the same placement: consistency / distance)")
    models = (("geometry ML", Terms()),
              ("MAP + C234 + H all 0.01", Terms(**GEO, compliance=C234, harmonic=ALL,
                                                sigma_harmonic=DEG(0.01))))
    for label, terms in models:
        everything = M.Data.of(data, data.placements)
        joint = M.fit(data.nominal, everything, terms)
        norm = np.linalg.norm(joint.residuals, axis=1)
        print(f"  {label}: fitted on all placements, noise {joint.sigma_noise:.3f} mm per axis")
        floors = []
        for k, p in enumerate(everything.names):
            mine = everything.placement == k
            own = M.fit(data.nominal, M.Data.of(data, [p]), terms)
            floor = mukca.score(own.model.positions, data, p)
            floors.append(floor.consistency)
            print(f"    {p:12s} residual RMS {np.sqrt(np.mean(norm[mine] ** 2)):.3f} (max "
                  f"{norm[mine].max():.3f}) in the joint fit, {own.residual_rms:.3f} fitted "
                  f"alone; floor {floor.consistency:.3f} / {floor.distance:.3f}")
        z = norm / (joint.sigma_noise * math.sqrt(3))
        top = np.argsort(-z)[:4]
        meas = data.meas.subset(data.rows(data.placements))
        print(f"    floor mean {np.mean(floors):.3f} mm; largest residuals (|r| / "
              "(sigma sqrt 3)): " + ", ".join(
                  f"{meas.placement[i]} hole_{meas.hole[i]} row {int(meas.touch[i])}: "
                  f"{norm[i]:.3f} mm ({z[i]:.1f})" for i in top))
        print(f"    touches above 3.5: {int(np.sum(z > 3.5))} of {len(z)}")


# --------------------------------------------------------------------- sections 3, 4
def information_table(data: mukca.RobotData) -> None:
    terms = Terms(**GEO, compliance=C234, sigma_compliance=1e-4)
    print(f"\n-- {data.name}: posterior std / prior std ({terms.label()}, "
          "compliance prior 1e-4 rad/Nm)")
    for placements in (data.placements, (data.placements[0],)):
        fit = M.fit(data.nominal, M.Data.of(data, placements), terms)
        L = fit.model.layout
        prior = L.prior_sigma()[:L.model_size]
        ratio = np.sqrt(np.diag(fit.covariance))[:L.model_size] / prior
        info = np.linalg.inv(fit.covariance[:L.model_size, :L.model_size]) * np.outer(prior,
                                                                                       prior)
        ev = np.linalg.eigvalsh(info)
        print(f"  fitted on {len(placements)} placement(s): {int(np.sum(ev > 2))} of "
              f"{L.model_size} directions informed (prior-scaled information > 2); "
              f"marginal ratios:")
        names = L.names[:L.model_size]
        print("    " + "  ".join(f"{n} {r:.2f}" for n, r in zip(names, ratio, strict=True)))
        print("    not informed (>= 0.9): " + ", ".join(n for n, r in zip(names, ratio,
                                                                        strict=True) if r >= 0.9))
        print("    weakly (0.5-0.9): " + ", ".join(n for n, r in zip(names, ratio, strict=True)
                                              if 0.5 <= r < 0.9))


def terms_table(data: mukca.RobotData) -> None:
    print(f"\n-- {data.name}: the non-geometric terms fitted on all placements (value +- std)")
    print("   gravity torque range per joint, Nm: " + " ".join(
        f"j{j + 1} {np.ptp(M.Data.of(data, data.placements).tau[:, j]):.1f}" for j in ALL))
    for terms in (Terms(**GEO, compliance=ALL, sigma_compliance=1e-4, payload=True),
                  Terms(**GEO, compliance=C234, harmonic=ALL, sigma_harmonic=DEG(0.01))):
        fit = M.fit(data.nominal, M.Data.of(data, data.placements), terms)
        L = fit.model.layout
        sd = np.sqrt(np.diag(fit.covariance))
        parts = []
        for k in range(L.geo.stop, L.model_size):
            name = L.names[k]
            if name[0] == "c" and name[1:].isdigit():
                parts.append(f"{name} {fit.model.x[k] * 1e6:.1f}+-{sd[k] * 1e6:.1f} urad/Nm")
            elif name == "payload":
                parts.append(f"payload {fit.model.x[k]:.2f}+-{sd[k]:.2f} kg")
            else:
                parts.append(f"{name} {math.degrees(fit.model.x[k]) * 1e3:.1f}+-"
                             f"{math.degrees(sd[k]) * 1e3:.1f} mdeg")
        print(f"  {terms.label()}: residual RMS {fit.residual_rms:.3f} mm")
        for k in range(0, len(parts), 4):
            print("    " + "; ".join(parts[k:k + 4]))


# --------------------------------------------------------------------- section 5
CANDIDATES = (("MAP", Terms(**GEO)),
              ("MAP+C234", Terms(**GEO, compliance=C234, sigma_compliance=1e-4)),
              ("MAP+C all", Terms(**GEO, compliance=ALL, sigma_compliance=1e-4)),
              ("MAP+H all", Terms(**GEO, harmonic=ALL, sigma_harmonic=DEG(0.05))),
              ("MAP+C234+H all", Terms(**GEO, compliance=C234, harmonic=ALL,
                                       sigma_harmonic=DEG(0.01))))


def lopo_score(data: mukca.RobotData, placements: tuple[str, ...], terms: Terms) -> float:
    """Mean consistency of fits without each training placement, scored on it."""
    scores = []
    for held in placements:
        rest = tuple(p for p in placements if p != held)
        fit = M.fit(data.nominal, M.Data.of(data, rest), terms)
        scores.append(mukca.score(fit.model.positions, data, held).consistency)
    return float(np.mean(scores))


def kfold_score(data: mukca.RobotData, placements: tuple[str, ...], terms: Terms,
                folds: int = 5) -> float:
    """Held-out touch residual RMS (mm) of k-fold over the touches (seeded split)."""
    full = M.Data.of(data, placements)
    rng = np.random.default_rng(0)
    fold = rng.permutation(len(full.q)) % folds
    errors = []
    for k in range(folds):
        keep = fold != k
        train = M.Data(full.q[keep], full.placement[keep], full.along[keep], full.names,
                       full.tau[keep], full.lines[keep])
        fit = M.fit(data.nominal, train, terms)
        test = M.Data(full.q[~keep], full.placement[~keep], full.along[~keep], full.names,
                      full.tau[~keep], full.lines[~keep])
        r, _ = M.Model(data.nominal, fit.model.layout, fit.model.x).residuals(test, False)
        errors.append(np.sum(r ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(errors))))


def selection_table(data: mukca.RobotData) -> None:
    print(f"\n-- {data.name}: terms chosen by validation inside the training set, then fitted "
          "on it and scored on the held-out placement(s)")
    ref = mukca.authors_reference(data)
    ref_all = mukca.mean_figures(list(ref.values())).consistency
    names = data.placements
    for rule in ("LOPO", "k-fold"):
        if rule == "LOPO" and len(names) < 3:
            continue
        chosen, held_scores = [], []
        for held in names:
            train = tuple(p for p in names if p != held)
            crit = lopo_score if rule == "LOPO" else kfold_score
            scores = {label: crit(data, train, terms) for label, terms in CANDIDATES}
            best = min(scores, key=scores.get)
            chosen.append(best)
            terms = dict(CANDIDATES)[best]
            fit = M.fit(data.nominal, M.Data.of(data, train), terms)
            held_scores.append(mukca.score(fit.model.positions, data, held).consistency)
        print(f"  (b) by {rule:6s}: chose {', '.join(chosen)}; held-out {np.mean(held_scores):.3f}"
              f" mm ({np.mean(held_scores) / ref_all:.2f}x)")
    chosen, scored = [], []
    for one in names:
        scores = {label: kfold_score(data, (one,), terms) for label, terms in CANDIDATES}
        best = min(scores, key=scores.get)
        chosen.append(best)
        fit = M.fit(data.nominal, M.Data.of(data, (one,)), dict(CANDIDATES)[best])
        scored += [mukca.score(fit.model.positions, data, p).consistency
                   for p in names if p != one]
    print(f"  (c) by k-fold: chose {', '.join(chosen)}; held-out mean {np.mean(scored):.3f} mm "
          f"({np.mean(scored) / ref_all:.2f}x)")


POSTHOC = (("MAP + C34", Terms(**GEO, compliance=(2, 3), sigma_compliance=1e-4)),
           ("MAP + C34 + H all, sh 0.01", Terms(**GEO, compliance=(2, 3), harmonic=ALL,
                                                sigma_harmonic=DEG(0.01))),
           ("MAP + H all, sh 0.01", Terms(**GEO, harmonic=ALL, sigma_harmonic=DEG(0.01))),
           ("MAP 0.1 mm / 0.05 deg, tool 20 mm", Terms(sigma_length=0.1, sigma_angle=DEG(0.05),
                                                      sigma_tool=20.0)),
           ("MAP 0.1 / 0.05, tool 20, C34 + H 0.01", Terms(
               sigma_length=0.1, sigma_angle=DEG(0.05), sigma_tool=20.0, compliance=(2, 3),
               harmonic=ALL, sigma_harmonic=DEG(0.01))))


def transfer_options() -> tuple[tuple[str, Terms], ...]:
    """Compliance with a robot-type prior: mean from the fit on all of panda_3, +-2 urad/Nm
    (on panda_3 itself this is in-sample)."""
    p3 = mukca.load_robot_data("panda_3")
    out = []
    for joints, name in ((C234, "C234"), ((2, 3), "C34")):
        terms = Terms(**GEO, compliance=joints, sigma_compliance=1e-4)
        fit = M.fit(p3.nominal, M.Data.of(p3, p3.placements), terms)
        mean = tuple(float(v) for v in fit.model.x[fit.model.layout.comp])
        out.append((f"MAP + {name} = panda_3's +-2e-6",
                    Terms(**GEO, compliance=joints, sigma_compliance=2e-6,
                          compliance_mean=mean)))
    return tuple(out)


def posthoc_table(data: mukca.RobotData) -> None:
    print(f"\n-- {data.name} (POST HOC): per-placement compliance fits (urad/Nm) and options "
          "chosen after panda_6 was seen")
    terms = Terms(**GEO, compliance=C234, sigma_compliance=1e-4)
    for p in data.placements:
        fit = M.fit(data.nominal, M.Data.of(data, [p]), terms)
        L, sd = fit.model.layout, np.sqrt(np.diag(fit.covariance))
        print(f"   {p:12s} " + "  ".join(f"{L.names[k]} {fit.model.x[k] * 1e6:6.1f} +- "
                                        f"{sd[k] * 1e6:4.1f}"
                                        for k in range(L.comp.start, L.comp.stop)))
    print(HEADER)
    for label, terms in POSTHOC + transfer_options():
        t = time.perf_counter()
        res = mukca.run_protocols(data, M.fit_function(data, terms),
                                  training=INFERRED_TRAINING[data.name])
        print(row(label, res, data, time.perf_counter() - t))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer options, no selection")
    parser.add_argument("--robots", default="panda_3,panda_6")
    args = parser.parse_args(argv)
    import os
    import warnings

    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    warnings.simplefilter("ignore")
    print(f"load average {os.getloadavg()[0]:.2f}")
    start = time.perf_counter()
    first = mukca.load_robot_data("panda_3")
    q = np.concatenate([mukca.load_robot_data(n).meas.q for n in mukca.ROBOTS])
    for label, robot in (("nominal", first.nominal), ("authors' panda_3", first.authors)):
        p = M.mdh_fk(M.rows_of(robot), np.array(robot.tool_xyz), q, jacobians=False)
        ref = mukca.robot_positions(robot)(q) - np.array(robot.base_xyz)
        print(f"numpy MDH vs optcal ({label}, base removed): "
              f"{np.abs(p - _unbase(robot, ref)).max():.1e} mm")
    print(f"example-robot-data Panda vs shared URDF, panda_hand_tcp: "
          f"{M.check_erd_kinematics(first.nominal):.1e} mm")
    for name in args.robots.split(","):
        if name == "panda_6":
            print("\n==== panda_6: HELD OUT (every option above was chosen on panda_3)")
        data = mukca.load_robot_data(name)
        options_table(data, args.quick)
        data_table(data)
        information_table(data)
        terms_table(data)
        if not args.quick:
            selection_table(data)
    print("\n==== POST HOC (after panda_6 was seen)")
    for name in args.robots.split(","):
        posthoc_table(mukca.load_robot_data(name))
    print(f"\ntotal {time.perf_counter() - start:.0f} s")
    return 0


def _unbase(robot, p_world: np.ndarray) -> np.ndarray:
    """World points (base translation already removed) in the base frame."""
    from optcal.model.transforms import rpy_matrix

    return p_world @ rpy_matrix(robot.base_rpy)


if __name__ == "__main__":
    sys.exit(main())
