"""``optcal identify ROBOT.yaml DATA.csv --out CALIBRATED.yaml [--plate PLATE.yaml]
[--json RESULT.json] [--report REPORT.pdf] [--truth TRUE.yaml] [--keep-outliers]
[--method nlp|lm|paper] [--fix NAMES] [--free NAMES] [--bound NAME=VALUE ...]
[--terms none|auto|compliance|harmonic|compliance,harmonic] [--max-iter N]
[--orientation-weight F] [--angle-unit deg|rad]``."""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option

HELP = ("identify the parameter corrections from the touches of the holes (or instrument "
        "points) and write the calibrated robot")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("data", metavar="DATA.csv",
                        help="measurement file (touches, instrument points or both)")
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
                        "nominal away from the data; plane touches are then fitted even "
                        "where whole surfaces held out do not support them")
    parser.add_argument("--terms", metavar="TERMS", default="auto",
                        help="joint terms beyond the geometry: auto (default: joint "
                        "compliance under gravity, with link masses, and first-harmonic joint "
                        "errors, with priors of the size real drives have, each kept only "
                        "where it predicts held-out poses better); none; or a comma-separated "
                        "list of compliance, harmonic, harmonic2 (the second harmonic; fitted "
                        "as asked, same priors)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the identifiability perturbation and samples")
    parser.add_argument("--max-iter", type=int, metavar="N",
                        help="iterations per solver stage (default: the solver's own limit, "
                        "100 for lm, 300 for nlp); a fit that reaches it is a warning")
    parser.add_argument("--hold-out", metavar="NAMES", default="",
                        help="comma-separated placements (or instrument set-ups) left out of "
                        "the fit, for optcal validate; the result and the calibrated robot "
                        "file name them")
    parser.add_argument("--orientation-weight", type=float, metavar="F",
                        help="6D rows: weight the orientations as F times their estimated "
                        "noise (1: as estimated; larger: the positions first); default: "
                        "chosen among 1, 3, 10, 30, 100, 1000 by the blocked held-out "
                        "validation of the positions")
    angle_unit_option(parser)


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def without_placements(meas, names: tuple[str, ...], file: str):
    """The measurements without the rows of the placements (or set-ups) ``names``;
    DataError for a name the data do not have, or when nothing would be left."""
    import numpy as np

    from optcal.exceptions import DataError

    present = list(dict.fromkeys(str(p) for p in meas.placement))
    unknown = [n for n in names if n not in present]
    if unknown:
        raise DataError(file, f"--hold-out: no placement or set-up {unknown[0]!r} in the data "
                        f"(it has {', '.join(present)})")
    keep = ~np.isin(meas.placement.astype(str), names)
    if not keep.any():
        raise DataError(file, "--hold-out leaves no row to fit")
    return meas.subset(np.flatnonzero(keep))


def _named_values(items: list[str], robot, flag: str) -> dict[str, float]:
    """{parameter: value} of ``NAME=VALUE`` options (mm, deg), in internal units (mm, rad);
    their values are checked by ``IdentifyOptions``, as in the Python API."""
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
                        "list of compliance, harmonic, harmonic2") from None
    if TermFamily.COMPLIANCE in families and not robot.has_inertials:
        raise DataError(file, "--terms compliance needs link masses (mass and com on "
                        "the joints of the robot file; optcal import-urdf carries a URDF's "
                        "inertials)", key="joints")
    return {"terms": families, "choose_terms": False}


def identify_with_files(robot, meas, plate, *, robot_file, data_file, plate_file=None,
                        truth=None, truth_file=None, desc: str = "identify",
                        held_out: tuple[str, ...] = (), **options):
    """Identify ``robot`` from ``meas`` (validation included, ``truth`` for simulations) and
    name the files (and the placements ``held_out`` of the data file) in the result: the one
    path of ``optcal identify`` and ``optcal demo``. ``options`` are
    ``optcal.identify.identify``'s keywords."""
    import warnings

    from optcal.identify import identify
    from optcal.progress import Progress

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with Progress(total=1, desc=desc, unit="step") as bar:
            result = identify(robot, meas, plate, truth=truth, progress=bar, **options)
    plate_doc = None
    if plate_file is not None:
        plate_doc = dict(result.plate or {"used_pattern": False}, file=str(plate_file))
    return result.with_sections(
        robot_info={"name": robot.name, "file": str(robot_file)},
        data=dict(result.data, file=str(data_file), held_out=list(held_out)), plate=plate_doc,
        truth=None if result.truth is None else dict(result.truth, file=str(truth_file)))


def output_files(result, out, json_path=None, report_path=None, desc: str = "report"
                 ) -> dict:
    """{path: text or bytes} of the calibrated robot, the result document and the PDF
    report, all made in memory (written together by ``atomic_write_texts``)."""
    import json

    from optcal.files.io_utils import to_plain
    from optcal.model.robot import robot_to_yaml

    doc = to_plain(result.to_dict())
    files = {out: robot_to_yaml(result.robot, result.calibration_section())}
    if json_path:
        files[json_path] = json.dumps(doc, indent=1) + "\n"
    if report_path:
        from optcal.progress import Progress
        from optcal.reports.identify import identify_report_bytes

        with Progress(total=1, desc=desc, unit="section") as bar:
            files[report_path] = identify_report_bytes(doc, progress=bar)
    return files


def warning_lines(result) -> list[str]:
    """The warnings every run repeats on standard error, one line each: nothing calibrated,
    a fit that did not converge, a scale the data cannot see."""
    from optcal.identify.result import non_convergence_message

    lines = []
    if result.solver.get("unchanged"):
        lines.append(f"nothing calibrated, the model written is the nominal: "
                     f"{result.solver['unchanged']}")
    unconverged = non_convergence_message(result.solver)
    if unconverged:
        lines.append(unconverged)
    if not result.scale_observable and result.method != "paper" and result.free_names:
        lines.append("the overall scale is not observable (no plate pattern, no prismatic "
                     "joint moving within a hole): the calibrated lengths keep the nominal's "
                     "scale; use --plate")
    return lines


def run(args) -> int:
    import sys

    from optcal.exceptions import OptcalError
    from optcal.files.io_utils import atomic_write_texts
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.model.robot import check_same_joints, load_robot

    robot = load_robot(args.robot)
    plate = load_plate(args.plate) if args.plate else None
    meas = load_measurements(args.data, robot, plate, angle_unit=args.angle_unit)
    held_out = _names(args.hold_out)
    if held_out:
        meas = without_placements(meas, held_out, args.data)
    truth = load_robot(args.truth) if args.truth else None
    if truth is not None:
        check_same_joints(truth, robot, args.truth, args.robot)
    layout = robot.layout(terms=True)
    for name in _names(args.fix) + _names(args.free):
        layout.index(name)  # one clear error for an unknown name
    terms = terms_option(args.terms, robot, args.robot)
    result = identify_with_files(
        robot, meas, plate, robot_file=args.robot, data_file=args.data,
        plate_file=args.plate, truth=truth, truth_file=args.truth, held_out=held_out,
        method=args.method,
        keep_outliers=args.keep_outliers, fixed=_names(args.fix), free=_names(args.free),
        bounds=_named_values(args.bound, robot, "--bound"),
        prior=_named_values(args.prior, robot, "--prior"), prior_class=args.prior_class,
        loss=args.loss, seed=args.seed, max_iter=args.max_iter, **terms,
        orientation_sigma_factor=args.orientation_weight,
        choose_planes=not args.force,
        leave_one_out=plate is not None and not args.no_leave_one_out)
    if not result.writable and not args.force:
        raise OptcalError(f"nothing written: {result.refusal} (--force writes it anyway)")
    table = result.table()
    atomic_write_texts(output_files(result, args.out, args.json, args.report))
    warnings = warning_lines(result)
    for line in warnings:
        sys.stderr.write(f"optcal identify: warning: {line}\n")
    print(table)
    written = [args.out] + [p for p in (args.json, args.report) if p]
    print(f"wrote {', '.join(written)}")
    return 0
