"""MUKCa's figures of merit on the shared real Pandas, and the three held-out protocols.

Run from the repository root: ``python benchmarks/mukca.py [--robots panda_3,panda_6]``.

The data (``datasets/mukca``, see its README): two spherical sockets 50 mm apart,
touched at several plate placements per robot. The authors' figures, per placement:

- consistency: for each socket, the mean distance of the ball centres FK(q) from their own
  mean; over both sockets, weighted by rows;
- distance error: ``| |mean_0 - mean_1| - 50 mm |``.

Models: the nominal URDF, the authors' calibrated URDF (both through optcal's URDF import)
and optcal (``optcal.identify.identify``
with the plate of ``optcal import-sockets``: the pattern, one unknown pose per placement):
geometry only (``terms=()``) and the default flags (the robust loss and the touches'
exclusion, joint compliance under gravity and first-harmonic joint errors with their
physical priors, each chosen by the blocked held-out validation, ``optcal.identify.choices``;
the link masses from example-robot-data's Panda, as ``optcal import-urdf --inertials``,
when it is installed, else harmonics only). The targets are judged on the default flags.
Protocols, each scored
only on placements the fit did not see:

- (a) the authors': panda_6 fitted on ``front`` (their config.yaml), scored on ``left`` and
  ``right``; panda_3's training placement is unknown, so their URDF is scored on every one;
- (b) all but one: fitted on every other placement, scored on the one left out;
- (c) one placement: fitted on each placement alone, scored on all the others; the mean
  over (fit, scored) pairs and the worst fit's mean.

The authors' reference in (b) and (c) is their URDF scored on every placement (its training
one included), as in the shared README; the summary also gives (b) against the authors on
their held-out placements only (panda_6: not ``front``; panda_3: not the placement where
their URDF scores best, ``frontcenter``, 0.151 mm and 0.001 mm distance error, presumably
theirs). The targets: (a) <= 0.90x, (b) <= 0.85x, (c) mean <= 1.05x the authors', and no
written model worse than the nominal on a held-out placement. The defaults were tuned
looking at panda_3 only; panda_6 is held out (judged, never tuned on). Exit code 1 when a
target is missed.

The module is also a small library for the research scripts (``benchmarks/research``): any
model is a function ``positions(q) -> (N, 3)`` mm, and any fit a function
``fit(placements) -> positions``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from optcal.files.measurements import Measurements, parse_measurements  # noqa: E402
from optcal.files.plate import Plate  # noqa: E402
from optcal.model.kinematics import sphere_positions  # noqa: E402
from optcal.model.robot import Robot  # noqa: E402

MUKCA = REPO / "datasets" / "mukca"
ROBOTS = ("panda_3", "panda_6")
SPACING_MM = 50.0
AUTHORS_TRAINING = {"panda_6": ("front",), "panda_3": None}  # None: not recorded
TARGETS = {"a": 0.90, "b": 0.85, "c": 1.05}

Positions = Callable[[np.ndarray], np.ndarray]  # q (N, n) rad -> sphere centres (N, 3) mm
Fit = Callable[[tuple[str, ...]], Positions]


# --------------------------------------------------------------------- data
@dataclass(frozen=True)
class RobotData:
    """One robot of the shared data: nominal and authors' models, touches, plate."""

    name: str
    nominal: Robot
    authors: Robot
    meas: Measurements
    plate: Plate

    @property
    def placements(self) -> tuple[str, ...]:
        return tuple(self.meas.placements())

    def rows(self, placements: Sequence[str]) -> np.ndarray:
        return np.flatnonzero(np.isin(self.meas.placement, list(placements)))

    def subset(self, placements: Sequence[str]) -> Measurements:
        return self.meas.subset(self.rows(placements))

    def sockets(self, placement: str) -> list[np.ndarray]:
        """Joint values (rad) of each socket of one placement, in hole order."""
        return [self.meas.q[rows] for pl, _, rows in self.meas.groups() if pl == placement]


def inertials_urdf() -> Path | None:
    """example-robot-data's Panda URDF (link inertials), None when it is not installed."""
    from importlib import metadata

    try:
        files = metadata.files("example-robot-data") or []
    except metadata.PackageNotFoundError:
        return None
    for f in files:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            return Path(f.locate())
    return None


def import_urdf(path: Path, inertials: Path | None = None) -> Robot:
    """The MDH robot of a Panda URDF, panda_link0 to ball_link (as ``optcal import-urdf``,
    with ``--inertials``)."""
    from optcal.files.urdf import (
        load_urdf_chain,
        robot_from_chain,
        same_joints_chain,
        with_chain_inertials,
    )

    chain = load_urdf_chain(path, "panda_link0", "ball_link")
    robot = robot_from_chain(chain)
    if inertials is not None:
        robot = with_chain_inertials(robot, same_joints_chain(inertials, chain))
    return robot


@cache
def load_robot_data(name: str) -> RobotData:
    """Nominal, authors' URDF and touches of ``name`` (through ``optcal.files.sockets``)."""
    from optcal.files.sockets import import_sockets

    if not MUKCA.is_dir():
        raise SystemExit(f"shared MUKCa data not found at {MUKCA}")
    nominal = import_urdf(MUKCA / "urdf" / "panda.urdf", inertials_urdf())
    authors = import_urdf(MUKCA / "calibrated_urdf" / name / "panda.urdf")
    imported = import_sockets(MUKCA / "data" / name, nominal, spacing=SPACING_MM)
    text = imported.table.to_csv(index=False, lineterminator="\n")
    meas = parse_measurements(text, nominal, file=f"{name}.csv", plate=imported.plate)
    return RobotData(name, nominal, authors, meas, imported.plate)


# --------------------------------------------------------------------- figures of merit
@dataclass(frozen=True)
class Figures:
    """The authors' figures on one placement, mm."""

    consistency: float
    distance: float


def figures(sockets: Sequence[np.ndarray], spacing: float = SPACING_MM) -> Figures:
    """Consistency and distance error from the sphere centres (N_k, 3) of each socket."""
    spread = np.concatenate([np.linalg.norm(p - p.mean(axis=0), axis=1) for p in sockets])
    means = [p.mean(axis=0) for p in sockets]
    distance = abs(float(np.linalg.norm(means[-1] - means[0])) - spacing) \
        if len(means) > 1 else float("nan")
    return Figures(float(spread.mean()), distance)


def robot_positions(robot: Robot) -> Positions:
    return lambda q: sphere_positions(robot, q)


def score(positions: Positions, data: RobotData, placement: str) -> Figures:
    """The authors' figures of a model on one placement."""
    return figures([positions(q) for q in data.sockets(placement)])


def mean_figures(items: Sequence[Figures]) -> Figures:
    return Figures(float(np.mean([f.consistency for f in items])),
                   float(np.mean([f.distance for f in items])))


# --------------------------------------------------------------------- protocols
@dataclass
class ProtocolResult:
    """The three protocols' held-out figures of one fitting method on one robot."""

    a: dict[str, Figures] = field(default_factory=dict)  # scored placement -> figures
    b: dict[str, Figures] = field(default_factory=dict)  # left-out placement -> figures
    c: dict[str, dict[str, Figures]] = field(default_factory=dict)  # fit -> scored -> figs
    seconds: float = 0.0

    def c_means(self) -> dict[str, Figures]:
        """Per fitted placement, the mean over the placements scored."""
        return {k: mean_figures(list(v.values())) for k, v in self.c.items()}

    def c_mean(self) -> Figures:
        return mean_figures([f for v in self.c.values() for f in v.values()])

    def c_worst(self) -> Figures:
        means = self.c_means()
        worst = max(means, key=lambda k: means[k].consistency)
        return means[worst]


def run_protocols(data: RobotData, fit: Fit, protocols: str = "abc",
                  training: tuple[str, ...] | None = None) -> ProtocolResult:
    """Fit with ``fit(placements)`` and score on held-out placements, for (a), (b), (c).

    ``training``: the placements of (a), by default the authors' (``AUTHORS_TRAINING``).
    Fits are cached by their placement set (panda_6's (a) is (c)'s ``front`` fit)."""
    cache: dict[tuple[str, ...], Positions] = {}

    def fitted(placements: tuple[str, ...]) -> Positions:
        key = tuple(sorted(placements))
        if key not in cache:
            cache[key] = fit(key)
        return cache[key]

    out = ProtocolResult()
    start = time.perf_counter()
    names = data.placements
    training = AUTHORS_TRAINING[data.name] if training is None else training
    if "a" in protocols and training is not None:
        model = fitted(training)
        out.a = {p: score(model, data, p) for p in names if p not in training}
    if "b" in protocols:
        for held in names:
            out.b[held] = score(fitted(tuple(p for p in names if p != held)), data, held)
    if "c" in protocols:
        for one in names:
            model = fitted((one,))
            out.c[one] = {p: score(model, data, p) for p in names if p != one}
    out.seconds = time.perf_counter() - start
    return out


def authors_training(data: RobotData) -> tuple[tuple[str, ...], bool]:
    """The authors' training placements and whether that is recorded (True) or inferred
    (False: the placement where their URDF scores best, for panda_3)."""
    known = AUTHORS_TRAINING[data.name]
    if known is not None:
        return known, True
    ref = authors_reference(data)
    return (min(ref, key=lambda p: ref[p].consistency),), False


def authors_reference(data: RobotData) -> dict[str, Figures]:
    """Their URDF scored on every placement."""
    model = robot_positions(data.authors)
    return {p: score(model, data, p) for p in data.placements}


WRITTEN: dict[tuple[str, str, tuple[str, ...]], bool] = {}  # (robot, options, fit) -> writable
FITS: dict[tuple[str, str, tuple[str, ...]], dict] = {}  # the same -> solver, choices


def optcal_fit(data: RobotData, **options) -> Fit:
    """optcal's identification with the plate pattern on the given placements (with its
    checks, as ``optcal identify`` runs it; whether it would write the model is kept in
    ``WRITTEN``)."""
    from optcal.identify import identify

    def fit(placements: tuple[str, ...]) -> Positions:
        result = identify(data.nominal, data.subset(placements), data.plate, **options)
        WRITTEN[(data.name, repr(sorted(options.items())), placements)] = result.writable
        choices = (result.fit or {}).get("choices") or {}
        new = (result.validation or {}).get("new_poses") or {}
        FITS[(data.name, repr(sorted(options.items())), placements)] = {
            "predicted": new.get("predicted_rms_mm"), "robot": result.robot,
            "converged": bool(result.solver.get("success")),
            "status": result.solver.get("status"),
            "terms": (choices.get("terms") or {}).get("chosen", "-"),
            "loss": choices.get("loss")}
        return robot_positions(result.robot)

    return fit


def written_worse(data: RobotData, result: ProtocolResult, options: dict) -> tuple[int, int, int]:
    """(written fits worse than the nominal on a held-out placement, written fits, refused)
    of protocol (c)."""
    nominal = {p: score(robot_positions(data.nominal), data, p) for p in data.placements}
    key = repr(sorted(options.items()))
    worse = written = refused = 0
    for one, scored in result.c.items():
        if WRITTEN.get((data.name, key, (one,)), True):
            written += 1
            worse += any(f.consistency >= nominal[p].consistency for p, f in scored.items())
        else:
            refused += 1
    return worse, written, refused


def held_out_rms(data: RobotData, model: Robot, placement: str) -> float:
    """The RMS distance (mm) of a placement's touches from their targets, the plate pattern's
    pose fitted to the model's sphere centres: the figure "predicted on new poses" predicts."""
    from optcal.identify import build_problem, make_options

    problem = build_problem(data.nominal, data.subset([placement]), data.plate,
                            make_options(terms=()))
    pos = sphere_positions(model, problem.q)
    targets = problem.observations.observations[0].fitted_targets(pos)
    return float(np.sqrt(np.mean(np.sum((pos - targets) ** 2, axis=1))))


def prediction_check(data: RobotData) -> list[str]:
    """The default's "predicted on new poses" of each all-but-one fit against the RMS on the
    placement it left out; printed; the misses where that placement lies inside the
    training data's coverage (or extrapolation not flagged)."""
    from optcal.identify.crossval import coverage, outside

    missed = []
    names = data.placements
    pairs = [(tuple(sorted(p for p in names if p != held)), (held,)) for held in names] + \
        [((one,), tuple(p for p in names if p != one)) for one in names]
    for train, held in pairs:
        fit = FITS.get((data.name, repr([]), train))
        if fit is None or fit["predicted"] is None:
            continue
        measured = float(np.sqrt(np.mean([held_out_rms(data, fit["robot"], h) ** 2
                                          for h in held])))
        beyond, reasons = outside(data.nominal, coverage(data.nominal,
                                                         data.subset(train).q),
                                  data.subset(held).q)
        share = 1.0 - float(beyond.mean())
        ratio = fit["predicted"] / measured
        inside = share >= 0.9
        what = f"fitted on {train[0]}" if len(train) == 1 else "without " + held[0]
        where = held[0] if len(held) == 1 else "the others"
        print(f"  {data.name} {what}: predicted on new poses {fit['predicted']:.4f} "
              f"mm, measured on {where} {measured:.4f} mm ({100 * (ratio - 1):+.0f} %), "
              f"{100 * share:.0f} % of those poses inside the training coverage"
              + ("" if inside else f" (extrapolation: {reasons[0]})"))
        if inside and abs(ratio - 1.0) > 0.2:
            missed.append(f"{data.name} {what}: predicted {fit['predicted']:.4f} mm against "
                          f"{measured:.4f} mm on {where} ({100 * (ratio - 1):+.0f} %)")
        if not inside and not reasons:
            missed.append(f"{data.name} {what}: extrapolation not flagged")
    return missed


def nominal_fit(data: RobotData) -> Fit:
    return lambda placements: robot_positions(data.nominal)


# --------------------------------------------------------------------- tables
@dataclass(frozen=True)
class Summary:
    """The headline figures (consistency, mm) of a method and its ratios to the authors."""

    a: float | None
    b: float
    c_mean: float
    c_worst: float
    ratio_a: float | None
    ratio_b: float
    ratio_c: float
    ratio_b_held: float  # (b) on the authors' held-out placements only, against them there


def summarise(result: ProtocolResult, data: RobotData) -> Summary:
    ref = authors_reference(data)
    ref_all = mean_figures(list(ref.values())).consistency
    a = ratio_a = None
    if result.a:
        a = mean_figures(list(result.a.values())).consistency
        ratio_a = a / mean_figures([ref[p] for p in result.a]).consistency
    b = mean_figures(list(result.b.values())).consistency
    c = result.c_mean().consistency
    held = [p for p in result.b if p not in authors_training(data)[0]]
    ratio_held = mean_figures([result.b[p] for p in held]).consistency / \
        mean_figures([ref[p] for p in held]).consistency
    return Summary(a, b, c, result.c_worst().consistency, ratio_a, b / ref_all, c / ref_all,
                   ratio_held)


def print_robot_table(data: RobotData, methods: dict[str, ProtocolResult]) -> None:
    """Per placement and per protocol, consistency / distance error (mm) of each method."""
    ref = authors_reference(data)
    nominal = {p: score(robot_positions(data.nominal), data, p) for p in data.placements}
    rows = sum(len(data.rows([p])) for p in data.placements)
    print(f"\n== {data.name}: {len(data.placements)} placements, {rows} touches "
          "(consistency / distance error, mm)")
    print(f"{'placement':12s} {'touches':>7s} {'nominal':>15s} {'authors URDF':>15s}"
          + "".join(f" {m + ' (b)':>15s} {m + ' (c) mean':>15s}" for m in methods))
    for p in data.placements:
        line = (f"{p:12s} {len(data.rows([p])):7d} {_pair(nominal[p])} {_pair(ref[p])}")
        for res in methods.values():
            c_scored = [v[p] for k, v in res.c.items() if p in v]
            line += f" {_pair(res.b[p]) if p in res.b else '':>15s}"
            line += f" {_pair(mean_figures(c_scored)) if c_scored else '':>15s}"
        print(line)
    print(f"{'mean':12s} {rows:7d} {_pair(mean_figures(list(nominal.values())))} "
          f"{_pair(mean_figures(list(ref.values())))}"
          + "".join(f" {_pair(mean_figures(list(r.b.values())))} {_pair(r.c_mean())}"
                    for r in methods.values()))
    for name, res in methods.items():
        if res.c:
            means = res.c_means()
            print(f"{name} (c) by fitted placement (mean over the others): "
                  + ", ".join(f"{k} {v.consistency:.3f}" for k, v in means.items()))
        if res.a:
            print(f"{name} (a) fitted on {', '.join(AUTHORS_TRAINING[data.name])}: "
                  + ", ".join(f"{k} {_pair(v)} (authors {_pair(ref[k])})"
                              for k, v in res.a.items()))
    if AUTHORS_TRAINING[data.name] is None:
        best = min(ref, key=lambda p: ref[p].consistency)
        print("(a) the authors' training placement is not recorded: their URDF on every "
              f"placement is the column above (best on {best}, {_pair(ref[best])}: "
              "presumably the one they fitted on)")


def _pair(f: Figures) -> str:
    return f"{f.consistency:.3f} / {f.distance:.3f}"


def print_summary(data: RobotData, name: str, s: Summary, seconds: float) -> None:
    a = "   n/a" if s.a is None else f"{s.a:.3f} ({s.ratio_a:.2f}x)"
    print(f"{data.name} {name:10s} (a) {a:>14s}  (b) {s.b:.3f} ({s.ratio_b:.2f}x)  "
          f"(c) mean {s.c_mean:.3f} ({s.ratio_c:.2f}x) worst {s.c_worst:.3f}; (b) on the "
          f"authors' held-out placements {s.ratio_b_held:.2f}x  "
          f"[{seconds:.1f} s]")


def check_targets(summaries: dict[str, Summary]) -> list[str]:
    missed = []
    for robot, s in summaries.items():
        for key, value in (("a", s.ratio_a), ("b", s.ratio_b), ("c", s.ratio_c)):
            if value is not None and value > TARGETS[key]:
                missed.append(f"{robot} ({key}) {value:.2f}x > {TARGETS[key]}x")
    return missed


def judge(summaries: dict[str, Summary], bad_written: dict[str, int]):
    """The targets (``benchmarks.harness.Targets``): the ratios to the authors' and no
    written calibration worse than the nominal on a held-out placement."""
    from benchmarks.harness import Targets

    return Targets("mukca").extend(
        [(f"{robot} ({key}) {value:.2f}x <= {TARGETS[key]}x", value <= TARGETS[key])
         for robot, s in summaries.items()
         for key, value in (("a", s.ratio_a), ("b", s.ratio_b), ("c", s.ratio_c))
         if value is not None]
        + [(f"{robot}: no written calibration worse than the nominal held out ({n})", n == 0)
           for robot, n in bad_written.items()])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default=",".join(ROBOTS),
                        help="comma-separated robots of the shared data")
    args = parser.parse_args(argv)
    import os
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    import warnings
    warnings.simplefilter("ignore")
    print(f"load average {os.getloadavg()[0]:.2f}")
    summaries, bad_written, convergence, predictions = {}, {}, {}, {}
    source = inertials_urdf()
    print("link inertials: " + (f"{source}" if source else "none (pip install "
                                "example-robot-data): the default tries harmonics only"))
    for name in args.robots.split(","):
        data = load_robot_data(name)
        auto: dict = {}  # the default flags
        optcal_fit(data, **auto)(data.placements)  # all together (convergence)
        methods = {"nominal": run_protocols(data, nominal_fit(data)),
                   "geometry": run_protocols(data, optcal_fit(data, terms=())),
                   "default": run_protocols(data, optcal_fit(data, **auto))}
        worse, written, refused = written_worse(data, methods["default"], auto)
        print(f"{name}: fitted on one placement (c), {written} calibrations written, "
              f"{refused} refused; written and worse than the nominal on a held-out "
              f"placement: {worse}")
        bad_written[name] = worse
        mine = {k[2]: v for k, v in FITS.items() if k[0] == name and k[1] == repr([])}
        stuck = [f"{'+'.join(k)}: {v['status']}" for k, v in mine.items() if not v["converged"]]
        print(f"{name}: {len(mine)} default fits (each placement, all but one, all), "
              f"{len(mine) - len(stuck)} converged" + (f"; not: {'; '.join(stuck)}"
                                                       if stuck else ""))
        for k, v in mine.items():
            loss = v["loss"]
            line = f"  fitted on {'+'.join(k)}: terms {v['terms']}"
            if loss:
                line += (f"; loss: {loss['chosen']} ({loss['reason']}); touches "
                         + ", ".join(loss.get("excluded_touches") or loss.get("kept_touches")))
            print(line)
        convergence[name] = stuck
        predictions[name] = prediction_check(data)
        print_robot_table(data, {k: methods[k] for k in ("geometry", "default")})
        for method, res in methods.items():
            s = summarise(res, data)
            print_summary(data, method, s, res.seconds)
        summaries[name] = summarise(methods["default"], data)
    missed = check_targets(summaries)
    missed += [f"{robot}: {n} written calibration(s) worse than the nominal held out"
               for robot, n in bad_written.items() if n]
    missed += [f"{robot}: {len(s)} fit(s) did not converge" for robot, s in
               convergence.items() if s]
    missed += [m for ms in predictions.values() for m in ms]
    print(f"targets (optcal default flags / authors): (a) <= {TARGETS['a']}x, (b) <= "
          f"{TARGETS['b']}x, (c) mean <= {TARGETS['c']}x: "
          + ("all met" if not missed else "missed: " + "; ".join(missed)))
    held = "not run" if "panda_6" not in summaries else (
        "all its targets met" if not any(m.startswith("panda_6") for m in missed)
        else "missed: " + "; ".join(m for m in missed if m.startswith("panda_6")))
    print("tuning: the defaults were tuned looking at panda_3 only (and IPA series B); "
          f"panda_6 is held out: {held}")
    parts = []
    for robot, s in summaries.items():
        a = "" if s.a is None else f"their protocol {s.a:.3f} mm ({s.ratio_a:.2f}x), "
        parts.append(f"{robot}: {a}all placements but one {s.b:.3f} mm ({s.ratio_b:.2f}x), "
                     f"each placement alone {s.c_mean:.3f} mm ({s.ratio_c:.2f}x, worst fit "
                     f"{s.c_worst:.3f}), {bad_written[robot]} written calibration(s) worse "
                     "than the nominal on a held-out placement")
    targets = judge(summaries, bad_written)
    targets.extend([(f"{robot}: every fit converged ({len(s)} did not)", not s)
                    for robot, s in convergence.items()])
    targets.extend([(m, False) for ms in predictions.values() for m in ms])
    return targets.finish(
        "Real data (the shared MUKCa Pandas), consistency on held-out placements, optcal with "
        "default flags against the authors' calibrated URDF (tuned on panda_3; panda_6 held "
        "out): " + "; ".join(parts)
        + f". Link inertials: {'example-robot-data' if source else 'none'}.")

if __name__ == "__main__":
    sys.exit(main())
