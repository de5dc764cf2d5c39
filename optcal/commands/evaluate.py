"""``optcal evaluate NOMINAL.yaml TRUE.yaml MODEL.yaml [--plate P] [--data D] [--json J]``."""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option

HELP = ("for simulation studies: position error of a model (and of the nominal) against the "
        "true robot after the best rigid alignment, and the hole-spacing figure")


def add_arguments(parser) -> None:
    parser.add_argument("nominal", metavar="NOMINAL.yaml", help="nominal robot file")
    parser.add_argument("truth", metavar="TRUE.yaml", help="true robot file (from simulate)")
    parser.add_argument("model", metavar="MODEL.yaml", help="robot file to judge (calibrated)")
    parser.add_argument("--plate", metavar="PLATE.yaml",
                        help="plate file: adds the plate region and, with --data, the "
                        "hole-spacing figure")
    parser.add_argument("--data", metavar="DATA.csv",
                        help="measurements: the hole-spacing figure of nominal and model")
    parser.add_argument("--json", metavar="OUT.json", help="write the figures as JSON")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the random configurations (default 0)")
    parser.add_argument("--count", type=int, default=300, metavar="N",
                        help="configurations per region (default 300)")
    angle_unit_option(parser, "--data")


def run(args) -> int:
    import json
    import sys
    import warnings

    import numpy as np

    from optcal.alignment import evaluate_models
    from optcal.exceptions import DataError
    from optcal.files.io_utils import atomic_write_text, to_plain
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.hole_spacing import ValidationWarning, validate
    from optcal.model.robot import check_same_joints, load_robot

    if args.count < 3:
        raise DataError(None, f"--count must be at least 3, got {args.count}")
    nominal = load_robot(args.nominal)
    truth = load_robot(args.truth)
    model = load_robot(args.model)
    for path, robot in ((args.truth, truth), (args.model, model)):
        check_same_joints(robot, nominal, path, args.nominal)
    plate = load_plate(args.plate) if args.plate else None
    meas = load_measurements(args.data, nominal, plate, angle_unit=args.angle_unit) \
        if args.data else None
    rng = np.random.default_rng(args.seed)
    evaluation = evaluate_models(nominal, truth, model, plate, rng=rng, count=args.count)
    doc = {"nominal": {"file": str(args.nominal)}, "truth": {"file": str(args.truth)},
           "model": {"file": str(args.model)}, "plate": args.plate, "data": args.data,
           "seed": args.seed, "regions": evaluation.to_dict(), "validation": None,
           "warnings": []}
    print(f"error against the truth after the best rigid alignment (mm), model "
          f"'{args.model}':")
    print(evaluation.table())
    if meas is not None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ValidationWarning)
            validation = validate(nominal, model, meas, plate)
        notes = list(dict.fromkeys(str(w.message) for w in caught))
        doc["warnings"] += notes
        doc["validation"] = validation.to_dict()
        print()
        if validation.before.pairs:
            print("hole spacing |distance - known spacing| (mm), before = nominal, "
                  "after = model:")
            print(validation.table())
        for note in notes:
            sys.stderr.write(f"optcal evaluate: warning: {note}\n")
    if args.json:
        atomic_write_text(args.json, json.dumps(to_plain(doc), indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
