"""``optcal identify ROBOT.yaml DATA.csv --out CALIBRATED.yaml [--plate PLATE.yaml]
[--json RESULT.json] [--report REPORT.pdf] [--truth TRUE.yaml] [--keep-outliers]
[--method nlp|lm|paper] [--fix NAMES] [--free NAMES] [--bound NAME=VALUE ...]
[--terms none|auto|compliance|harmonic|compliance,harmonic]``."""

from __future__ import annotations

HELP = ("identify the parameter corrections from the touches of the holes and write the "
        "calibrated robot")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("data", metavar="DATA.csv", help="measurement file (the touches)")
    parser.add_argument("--out", required=True, metavar="CALIBRATED.yaml",
                        help="calibrated robot file (robot schema + calibration:)")
    parser.add_argument("--plate", metavar="PLATE.yaml",
                        help="use the known hole pattern (one unknown pose per placement)")
    parser.add_argument("--json", metavar="RESULT.json", help="write the full result")
    parser.add_argument("--report", metavar="REPORT.pdf", help="write the PDF report")
    parser.add_argument("--truth", metavar="TRUE.yaml",
                        help="true robot (simulations): error after rigid alignment")
    parser.add_argument("--keep-outliers", action="store_true",
                        help="do not flag, exclude and refit outlying touches")
    parser.add_argument("--method", choices=("lm", "nlp", "paper"), default="lm",
                        help="lm: bounded Gauss-Newton/Levenberg-Marquardt with OSQP steps "
                        "(default); nlp: IPOPT (the same objective and optimum, slower); "
                        "paper: the seed paper's one linear step")
    parser.add_argument("--fix", metavar="NAMES", default="",
                        help="comma-separated parameters to keep at their nominal values")
    parser.add_argument("--free", metavar="NAMES", default="",
                        help="comma-separated parameters to identify even if redundant")
    parser.add_argument("--bound", metavar="NAME=VALUE", action="append", default=[],
                        help="half-width of a correction's bound, mm, deg or deg/Nm "
                        "(repeatable; defaults 20 mm, 10 deg, 0.05 deg/Nm)")
    parser.add_argument("--loss", choices=("huber", "soft_l1", "squared"), default="huber",
                        help="robust loss of the touch residuals (default huber)")
    parser.add_argument("--no-leave-one-out", action="store_true",
                        help="with --plate, skip the leave-one-hole-out validation refits")
    parser.add_argument("--prior", metavar="NAME=SIGMA", action="append", default=[],
                        help="1-sigma of a parameter's prior, mm, deg or deg/Nm (repeatable; "
                        "overrides the prior class and the robot file's prior: section)")
    parser.add_argument("--prior-class", metavar="CLASS",
                        choices=("evidence", "precision", "industrial", "standard", "loose",
                                 "none"),
                        help="tolerance class of the prior (default: the robot file's, else "
                        "evidence: one 1-sigma per group of lengths, angles, tool and joint "
                        "terms estimated from the data by their marginal likelihood; fixed "
                        "classes: precision, industrial, standard (2 mm, 1 deg, tool 10 mm), "
                        "loose; none: no prior)")
    parser.add_argument("--force", action="store_true",
                        help="write the calibrated robot even when the data do not fit the "
                        "robot file, or the model is predicted or shown worse than the "
                        "nominal away from the data")
    parser.add_argument("--terms", metavar="TERMS", default="none",
                        help="joint terms beyond the geometry: none (default); auto (joint "
                        "compliance under gravity, with link masses, and first-harmonic joint "
                        "errors, each kept only where leave-one-placement-out shows it pays); "
                        "or compliance, harmonic, compliance,harmonic (fitted as asked)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the identifiability perturbation and samples")


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _named_values(items: list[str], robot, flag: str) -> dict[str, float]:
    """{parameter: value} of ``NAME=VALUE`` options (mm, deg), in internal units (mm, rad)."""
    import math

    from optcal.exceptions import DataError

    layout = robot.layout(terms=True)
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in layout.names:
            raise DataError(None, f"{flag} '{item}': expected NAME=VALUE with NAME one of "
                            f"the parameters ({', '.join(layout.names)})")
        try:
            number = float(value)
        except ValueError:
            raise DataError(None, f"{flag} '{item}': '{value}' is not a number") from None
        if not (math.isfinite(number) and number > 0):
            raise DataError(None, f"{flag} '{item}': the value must be positive")
        k = layout.index(name)
        out[name] = number if layout.is_length()[k] else math.radians(number)
    return out


def terms_option(text: str, robot, file: str) -> dict:
    """The identify() keywords of ``--terms``: ``terms`` and ``choose_terms`` (``file``: the
    robot file, named when compliance lacks link masses)."""
    from optcal.exceptions import DataError
    from optcal.model.joint_terms import TermFamily

    text = text.strip().lower()
    if text in ("", "none"):
        return {"terms": (), "choose_terms": False}
    if text == "auto":
        families = [TermFamily.HARMONIC] + ([TermFamily.COMPLIANCE] if robot.has_inertials
                                            else [])
        return {"terms": tuple(families), "choose_terms": True}
    try:
        families = tuple(TermFamily(t.strip()) for t in text.split(",") if t.strip())
    except ValueError:
        raise DataError(None, f"--terms '{text}': expected none, auto or a comma-separated "
                        "list of compliance, harmonic") from None
    if TermFamily.COMPLIANCE in families and not robot.has_inertials:
        raise DataError(file, "--terms compliance needs link masses (mass and com on "
                        "the joints of the robot file; optcal import-urdf carries a URDF's "
                        "inertials)", column="joints")
    return {"terms": families, "choose_terms": False}


def run(args) -> int:
    import importlib
    import json
    import sys
    import warnings

    from optcal.exceptions import ModelError, OptcalError
    from optcal.files.io_utils import atomic_write_text, to_plain
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.identify import identify
    from optcal.model.robot import load_robot, robot_to_yaml
    from optcal.progress import Progress

    robot = load_robot(args.robot)
    plate = load_plate(args.plate) if args.plate else None
    meas = load_measurements(args.data, robot, plate)
    truth = load_robot(args.truth) if args.truth else None
    if truth is not None and tuple(j.type for j in truth.joints) != \
            tuple(j.type for j in robot.joints):
        raise ModelError(f"{args.truth}: the true robot's joints differ from the nominal's")
    layout = robot.layout(terms=True)
    for name in _names(args.fix) + _names(args.free):
        layout.index(name)  # one clear error for an unknown name
    terms = terms_option(args.terms, robot, args.robot)
    writer = None
    if args.report:
        try:
            writer = importlib.import_module("optcal.reports.identify").write_identify_report
        except (ImportError, AttributeError):
            raise OptcalError("--report needs optcal.reports.identify.write_identify_report, "
                              "which this installation lacks") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with Progress(total=1, desc="identify", unit="fit") as bar:
            result = identify(robot, meas, plate, method=args.method,
                              keep_outliers=args.keep_outliers, fixed=_names(args.fix),
                              free=_names(args.free),
                              bounds=_named_values(args.bound, robot, "--bound"),
                              prior=_named_values(args.prior, robot, "--prior"),
                              prior_class=args.prior_class, loss=args.loss, seed=args.seed,
                              truth=truth, **terms,
                              leave_one_out=plate is not None and not args.no_leave_one_out)
            bar(1)
    result = result.with_sections(
        robot_info={"name": robot.name, "file": str(args.robot)},
        data=dict(result.data, file=str(args.data)),
        plate=None if plate is None else {"file": str(args.plate), "used_pattern": True},
        truth=None if result.truth is None else dict(result.truth, file=str(args.truth)))
    if not result.writable and not args.force:
        raise OptcalError(f"nothing written: {result.refusal} (--force writes it anyway)")
    doc = result.to_dict()
    table = result.table()  # before writing anything: nothing partial on failure
    if writer is not None:
        writer(doc, args.report)
    if args.json:
        atomic_write_text(args.json, json.dumps(to_plain(doc), indent=1) + "\n")
    atomic_write_text(args.out, robot_to_yaml(result.robot, result.calibration_section()))
    print(table)
    written = [args.out] + [p for p in (args.json, args.report) if p]
    print(f"wrote {', '.join(written)}")
    if not result.scale_observable and result.method != "paper" and result.free_names:
        sys.stderr.write("optcal identify: warning: the overall scale is not observable "
                         "(no plate pattern, no prismatic joint moving within a hole): the "
                         "calibrated lengths keep the nominal's scale; use --plate\n")
    if not result.success:
        sys.stderr.write(f"optcal identify: warning: the solver did not converge "
                         f"({result.status}); the files hold its last iterate\n")
    return 0
