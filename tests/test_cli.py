"""The command line: help for every command, version, one-line errors, nothing partial
written, and ``optcal fk`` against Pinocchio."""

import csv
import subprocess
import sys

import numpy as np
import pytest

from optcal import __version__
from optcal.cli import COMMANDS, main
from optcal.files.measurements import load_measurements
from optcal.model.kinematics import sphere_positions
from optcal.model.pinocchio_model import pinocchio_sphere_positions
from optcal.model.robot import load_robot
from tests.conftest import PLATE_PATH, REPO, SEED_TABLE, any_robot_path, robot_path

HEAVY = ("numpy", "casadi", "pandas", "pinocchio", "cvxpy", "matplotlib", "reportlab", "scipy",
         "yaml", "planning")


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: optcal {command}")
    assert "--debug" in out


def test_top_level_help_lists_every_command(cli):
    proc = cli("--help")
    assert proc.returncode == 0 and proc.stderr == ""
    for command in COMMANDS:
        assert command in proc.stdout


def test_version(cli):
    proc = cli("--version")
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"optcal {__version__}"


def test_help_imports_no_heavy_library():
    """Building the parser (what ``optcal --help`` does) imports only the standard library."""
    code = ("import sys, optcal.cli; optcal.cli.build_parser(); "
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("args", [
    ("fk",),                               # missing arguments
    ("no-such-command",),
    ("fk", "robot.yaml", "data.csv"),      # --out missing
    ("fk", "--bogus-option", "a", "b", "--out", "c"),
])
def test_usage_errors_are_one_line(args, cli, tmp_path):
    proc = cli(*args, cwd=tmp_path)
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def _copy_inputs(tmp_path):
    robot, data = tmp_path / "robot.yaml", tmp_path / "data.csv"
    robot.write_text(robot_path("paper-p5r").read_text())
    data.write_text(SEED_TABLE.read_text())
    return robot, data


@pytest.mark.parametrize("case", ["missing robot", "missing data", "bad value", "out is a dir"])
def test_bad_input_one_line_and_nothing_written(case, cli, tmp_path):
    robot, data = _copy_inputs(tmp_path)
    out = tmp_path / "out.csv"
    if case == "missing robot":
        robot.unlink()
    elif case == "missing data":
        data.unlink()
    elif case == "bad value":
        data.write_text(data.read_text().replace("-37.80", "-37.8o"))
    else:
        out = tmp_path / "folder"
        out.mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = cli("fk", robot, data, "--out", out)
    assert proc.returncode != 0
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("optcal fk: ")
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if case == "bad value":
        assert "line 3" in proc.stderr and "column 'j2'" in proc.stderr


def test_debug_shows_the_traceback(cli, tmp_path):
    robot, data = _copy_inputs(tmp_path)
    data.write_text("hole,j1\n1,2\n")
    proc = cli("fk", robot, data, "--out", tmp_path / "o.csv", "--debug")
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr and "DataError" in proc.stderr


@pytest.mark.parametrize("name", ["paper-p5r", "mixed_prismatic"])
def test_fk_appends_exact_positions(name, cli, tmp_path):
    robot_file = any_robot_path(name)
    robot = load_robot(robot_file)
    if name == "paper-p5r":
        data = SEED_TABLE
    else:  # a measurement file of the rad robot with placements and an extra column
        rng = np.random.default_rng(9)
        q = rng.uniform(-1, 1, (12, robot.n_joints))
        data = tmp_path / "in.csv"
        rows = ["placement,hole,note," + ",".join(robot.joint_names)]
        rows += [f"{'A' if k < 6 else ''},{k % 3 + 1},n{k},"
                 + ",".join(repr(float(v)) for v in q[k]) for k in range(12)]
        data.write_text("\n".join(rows) + "\n")
    out = tmp_path / "pos.csv"
    proc = cli("fk", robot_file, data, "--out", out)
    assert proc.returncode == 0, proc.stderr
    with open(data, newline="") as fh:
        original = list(csv.reader(fh))
    with open(out, newline="") as fh:
        written = list(csv.reader(fh))
    assert written[0] == original[0] + ["x", "y", "z"]
    assert len(written) == len(original)
    for a, b in zip(original[1:], written[1:], strict=True):
        assert b[:-3] == a  # the input columns are kept, text unchanged
    xyz = np.array([[float(v) for v in row[-3:]] for row in written[1:]])
    m = load_measurements(data, robot)
    expected = sphere_positions(robot, m.q)
    assert xyz.tobytes() == expected.tobytes()  # exact round trip of the written numbers
    assert np.max(np.abs(xyz - pinocchio_sphere_positions(robot, m.q))) < 1e-9
    assert "wrote" in proc.stdout


def test_simulate_writes_both_files_or_neither(cli, tmp_path):
    """The true robot cannot be written (its path is a folder): the data file is not either."""
    (tmp_path / "truth").mkdir()
    proc = cli("simulate", robot_path("industrial6r"), PLATE_PATH, "--out", tmp_path / "d.csv",
               "--truth", tmp_path / "truth", "--placements", "A", "--touches", "1")
    assert proc.returncode != 0
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["truth"]
    assert list((tmp_path / "truth").iterdir()) == []


def test_written_files_get_the_usual_permissions(tmp_path):
    import os
    import stat

    from optcal.files.io_utils import atomic_write_bytes, atomic_write_text

    mask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        atomic_write_bytes(tmp_path / "b.pdf", b"x")
    finally:
        os.umask(mask)
    for name in ("a.txt", "b.pdf"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644


def test_a_warning_is_one_line_without_its_source(monkeypatch, capsys):
    import warnings

    import optcal.commands.fk as fk

    def run(args):
        warnings.warn("placement B hole 3:\n  only 39 feasible candidates", UserWarning,
                      stacklevel=1)
        return 0

    monkeypatch.setattr(fk, "run", run)
    assert main(["fk", "robot.yaml", "data.csv", "--out", "pos.csv"]) == 0
    err = capsys.readouterr().err
    assert err == "optcal fk: warning: placement B hole 3: only 39 feasible candidates\n"
