"""``optcal capture PLAN.csv ROBOT.yaml --out DATA.csv [--plate PLATE.yaml]
[--source manual|sim:TRUE.yaml|ur-rtde:HOST] [--host 127.0.0.1] [--port 8765]``."""

from __future__ import annotations

from optcal.commands.arguments import noise_options

HELP = ("a local web page that guides the operator through the plan touch by touch and "
        "records the readings")


def add_arguments(parser) -> None:
    parser.add_argument("plan", metavar="PLAN.csv", help="the plan (optcal plan)")
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("--out", required=True, metavar="DATA.csv",
                        help="measurement CSV, rewritten after every touch; an existing one "
                        "of the same plan is resumed")
    parser.add_argument("--plate", metavar="PLATE.yaml",
                        help="plate file: checks against the hole pattern, identification "
                        "with it at the end; needed by the simulator")
    parser.add_argument("--source", default="manual", metavar="SOURCE",
                        help="manual (typed or pasted on the page, default), sim:TRUE.yaml "
                        "(the simulated true robot) or ur-rtde:HOST (a UR controller; needs "
                        "the extra optcal[capture-ur])")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1, this computer only)")
    parser.add_argument("--port", type=int, default=8765,
                        help="port (default 8765; 0 picks a free one)")
    parser.add_argument("--calibrated", metavar="CALIBRATED.yaml",
                        help="calibrated robot written at the end (default DATA_calibrated."
                        "yaml beside DATA.csv, with DATA_result.json and DATA_report.pdf)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the simulator's noise (default 0)")
    noise_options(parser, "simulator: ")
    parser.add_argument("--sim-misseat", action="append", default=[],
                        metavar="PLACEMENT:HOLE:TOUCH=MM",
                        help="simulator: seat that touch's first reading MM mm off the hole "
                        "(random direction), or =DX,DY,DZ (world, mm); HOLE @FACE: a face "
                        "touch, MM mm off the face along its normal; repeatable (for "
                        "testing the checks)")
    parser.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                        help="stop serving after this many seconds (default: until Ctrl-C)")


def run(args) -> int:
    import signal
    import sys
    import threading
    from pathlib import Path

    from optcal.capture.plan import load_capture_plan, slot_label
    from optcal.capture.server import make_server
    from optcal.capture.session import CaptureSession, Outputs
    from optcal.capture.sources import MisSeat, SourceSpec, make_source
    from optcal.exceptions import DataError
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot

    if not 0 <= args.port <= 65535:
        raise DataError(None, f"--port must be between 0 and 65535, got {args.port}")
    if args.timeout is not None and not args.timeout > 0:
        raise DataError(None, f"--timeout must be positive, got {args.timeout}")
    robot = load_robot(args.robot)
    plate = load_plate(args.plate) if args.plate else None
    plan = load_capture_plan(args.plan, robot, plate)
    misseats = tuple(MisSeat.parse(text) for text in args.sim_misseat)
    for misseat in misseats:
        if plan.find(misseat.key) is None:
            placement, slot, touch = misseat.key
            raise DataError(None, f"--sim-misseat: placement {placement}, {slot_label(slot)}, "
                            f"touch {touch} is not in the plan")
    outputs = Outputs.beside(args.out, args.calibrated)
    spec = SourceSpec.parse(args.source)
    source = make_source(spec, robot, plate, seed=args.seed, seat_noise=args.seat_noise,
                         joint_noise=args.joint_noise, misseats=misseats)

    def log(message: str) -> None:
        print(f"optcal capture: {message}", flush=True)

    try:
        session = CaptureSession(robot, plan, plate, outputs, source, robot_file=args.robot,
                                 plate_file=args.plate, log=log)
        server = make_server(session, args.host, args.port)
    except BaseException:
        source.close()
        raise
    print(f"open {server.url()}", flush=True)  # the first line on standard output
    state = session.state()
    resumed = f", resumed from {Path(args.out).name}" if session.resumed else ""
    log(f"{state['done']} of {state['total']} touches recorded{resumed}; readings from "
        f"{source.label}; Ctrl-C stops")
    if not _loopback(args.host):
        log(f"listening on {args.host}, not only this computer: whoever has the URL (its "
            "token) can record touches")

    def stop(*_):
        threading.Thread(target=server.shutdown, daemon=True).start()

    # Ctrl-C as SIGTERM: also when this process was started with SIGINT ignored (a
    # background job of a non-interactive shell), where Python raises no KeyboardInterrupt
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    timer = None
    if args.timeout is not None:
        timer = threading.Timer(args.timeout, stop)
        timer.daemon = True
        timer.start()
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if timer is not None:
            timer.cancel()
        server.server_close()
        session.close()
    state = session.state()
    sys.stdout.write(f"optcal capture: stopped; {state['done']} of {state['total']} touches "
                     f"recorded in {args.out}\n")
    return 0


def _loopback(host: str) -> bool:
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
