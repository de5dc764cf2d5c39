"""optcal compensate on robot programs, end to end through the command line."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from optcal.files.measurements import load_measurements
from optcal.model.robot import save_robot
from optcal.programs import read_program
from tests.conftest import robot_path
from tests.program_data import PROGRAMS, SAMPLES, check_compensated, robots


@pytest.fixture(scope="module")
def calibrated_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calibrated")
    out = {}
    for name in ("ur5", "industrial6r"):
        _, calibrated = robots(name)
        save_robot(calibrated, folder / f"{name}.yaml")
        out[name] = folder / f"{name}.yaml"
    return out


@pytest.mark.slow
@pytest.mark.parametrize("sample", ["pick_place.script", "palletize.dat", "MainModule.mod"])
def test_cli_compensates_a_program(cli, tmp_path, calibrated_files, sample):
    name = SAMPLES[sample]
    out = tmp_path / sample
    done = cli("compensate", calibrated_files[name], robot_path(name), PROGRAMS / sample,
               "--out", out)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    total = len(read_program(PROGRAMS / sample).targets)
    moved = sum(int(line.split(": ")[1].split(" of ")[0]) for line in lines[:2]
                if "of" in line)
    assert moved == total and lines[-1] == f"wrote {out}"
    assert "max joint change" in lines[0] or "none" in lines[0]
    nominal, calibrated = robots(name)
    from optcal.model.robot import load_robot

    calibrated = load_robot(calibrated_files[name])  # as the command read it
    check_compensated(PROGRAMS / sample, out, nominal, calibrated)


def test_a_program_found_by_its_content(cli, tmp_path, calibrated_files):
    source = tmp_path / "pick_place.bak"
    shutil.copy(PROGRAMS / "pick_place.script", source)
    out = tmp_path / "compensated.bak"
    done = cli("compensate", calibrated_files["ur5"], robot_path("ur5"), source, "--out", out)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes() != source.read_bytes()
    assert b"set_tcp(p[0.0, 0.0, 0.12, 0.0, 0.0, 0.0])" in out.read_bytes()


def test_a_table_keeps_todays_behaviour(cli, tmp_path, calibrated_files):
    targets = tmp_path / "targets.txt"
    targets.write_text("placement,hole,j1,j2,j3,j4,j5,j6\nA,1,10,20,30,0,40,0\n")
    out = tmp_path / "commands.csv"
    done = cli("compensate", calibrated_files["industrial6r"], robot_path("industrial6r"),
               targets, "--out", out)
    assert done.returncode == 0, done.stderr
    nominal, _ = robots("industrial6r")
    q = load_measurements(out, nominal).q
    assert np.degrees(np.abs(q - np.radians([[10, 20, 30, 0, 40, 0]]))).max() > 1e-3
    done = cli("compensate", calibrated_files["industrial6r"], robot_path("industrial6r"),
               targets, "--out", out, "--tcp", "0,0,110,0,0,0")
    assert done.returncode == 2 and "--tcp applies to programs only" in done.stderr


PARTIAL = ("DEF a( )\r\nPTP {A1 0, A2 -10, A3 20, A4 0, A5 60, A6 0}\r\n; only A1\r\n"
           "PTP {A1 45}\r\nLIN {X 5000, Y 0, Z 0, A 0, B 0, C 0}\r\nEND\r\n")


def test_targets_that_cannot_be_compensated(cli, tmp_path, calibrated_files):
    program = tmp_path / "a.src"
    program.write_bytes(PARTIAL.encode())
    out = tmp_path / "out.src"
    args = ("compensate", calibrated_files["industrial6r"], robot_path("industrial6r"), program,
            "--out", out)
    done = cli(*args)
    assert done.returncode == 2 and not out.exists()
    assert done.stderr.count("\n") == 1
    assert f"{program}, line 4: cannot compensate this target (PTP on line 4): it is a " \
           "partial target" in done.stderr and "2 targets fail; --keep-failed" in done.stderr
    done = cli(*args, "--keep-failed")
    assert done.returncode == 0, done.stderr
    assert "joint targets: 1 of 2 compensated" in done.stdout
    assert "not compensated, kept unchanged: line 5 (LIN on line 5): no joint solution" \
        in done.stdout
    new = out.read_bytes().split(b"\r\n")
    old = program.read_bytes().split(b"\r\n")
    assert new[3:] == old[3:] and new[1] != old[1]


def test_robots_that_do_not_fit(cli, tmp_path, calibrated_files):
    out = tmp_path / "x.script"
    done = cli("compensate", robot_path("paper-p5r"), robot_path("paper-p5r"),
               PROGRAMS / "pick_place.script", "--out", out)
    assert done.returncode == 2 and not out.exists()
    assert done.stderr.count("\n") == 1 and "drives 6 revolute joints" in done.stderr


def test_a_malformed_program_names_its_line(cli, tmp_path, calibrated_files):
    program = tmp_path / "bad.mod"
    program.write_text("MODULE M\n  ! fine\n  CONST robtarget p := [[1, 2, 3], [1, 0, 0, 0]];\n"
                       "ENDMODULE\n")
    out = tmp_path / "out.mod"
    done = cli("compensate", calibrated_files["industrial6r"], robot_path("industrial6r"),
               program, "--out", out)
    assert done.returncode == 2 and not out.exists()
    assert done.stderr.strip() == (f"optcal compensate: error: {program}, line 3: a robtarget "
                                   "[[x, y, z], [q1, q2, q3, q4], [cf1, cf4, cf6, cfx], "
                                   "[eax_a, ..., eax_f]] has 4 parts, this one has 2")


def test_a_program_without_targets(cli, tmp_path, calibrated_files):
    program = tmp_path / "empty.src"
    program.write_text("DEF empty( )\nPTP XHOME\nEND\n")
    done = cli("compensate", calibrated_files["industrial6r"], robot_path("industrial6r"),
               program, "--out", tmp_path / "o.src")
    assert done.returncode == 2 and "no motion targets" in done.stderr and ".dat" in done.stderr
