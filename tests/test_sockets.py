"""optcal.files.sockets and ``optcal import-sockets``: MUKCa's socket recordings (shared data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from optcal.exceptions import DataError
from optcal.files.measurements import load_measurements
from optcal.files.plate import load_plate
from optcal.files.sockets import AngleUnit, import_sockets
from optcal.files.urdf import load_urdf_chain, robot_from_chain
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot

MUKCA = Path(__file__).resolve().parents[1] / "datasets" / "mukca"
PLACEMENTS = {"panda_3": ("backcenter", "backleft", "backright", "frontcenter", "frontleft",
                          "frontright"),
              "panda_6": ("front", "left", "right")}


def mukca(*parts: str) -> Path:
    """A path in the bundled MUKCa data; fails (does not skip) when it is missing."""
    path = MUKCA.joinpath(*parts)
    if not path.exists():
        pytest.fail(f"bundled MUKCa data missing: {path} (datasets/mukca of the repository)")
    return path


@pytest.fixture(scope="module")
def panda_file(tmp_path_factory) -> Path:
    """The nominal Panda as ``optcal import-urdf`` writes it."""
    from tests.conftest import run_cli

    out = tmp_path_factory.mktemp("panda") / "panda.yaml"
    done = run_cli("import-urdf", mukca("urdf", "panda.urdf"), "--base", "panda_link0",
                   "--tip", "ball_link", "--out", out)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def panda(panda_file):
    return load_robot(panda_file)


def raw_rows(robot_name: str, placement: str, hole: int) -> np.ndarray:
    return np.loadtxt(mukca("data", robot_name, placement, f"hole_{hole}.csv"), delimiter=",",
                      ndmin=2)


@pytest.mark.parametrize("robot_name", sorted(PLACEMENTS))
def test_shared_data_read_as_recorded(robot_name, panda):
    data = import_sockets(mukca("data", robot_name), panda)
    table, plate = data.table, data.plate
    assert tuple(plate.placements) == PLACEMENTS[robot_name]
    assert plate.holes == {"0": (0.0, 0.0, 0.0), "1": (50.0, 0.0, 0.0)}
    assert list(table.columns[:3]) == ["placement", "hole", "touch"]
    q_file = table[list(panda.joint_names)].to_numpy(float)
    start = 0
    for placement in PLACEMENTS[robot_name]:
        for hole in (0, 1):
            rows = raw_rows(robot_name, placement, hole)
            block = table.iloc[start:start + len(rows)]
            assert set(block["placement"]) == {placement}
            assert set(block["hole"]) == {str(hole)}
            assert block["touch"].tolist() == list(range(1, len(rows) + 1))
            # radians in the files, degrees in the robot file
            np.testing.assert_allclose(np.radians(q_file[start:start + len(rows)]), rows,
                                       rtol=0, atol=1e-15)
            start += len(rows)
    assert start == len(table) == {"panda_3": 387, "panda_6": 199}[robot_name]
    assert data.outside_limits(panda) == 0


def test_rough_placements_from_the_nominal(panda):
    data = import_sockets(mukca("data", "panda_6"), panda)
    for name in PLACEMENTS["panda_6"]:
        centres = [sphere_positions(panda, f.q).mean(axis=0) for f in data.files
                   if f.placement == name]
        seated = data.plate.seated_points_world(name)
        # x from hole 0 towards hole 1; the mid point of the two holes matches exactly
        x = seated[1] - seated[0]
        seen = centres[1] - centres[0]
        sine = np.linalg.norm(np.cross(x, seen)) / np.linalg.norm(x) / np.linalg.norm(seen)
        assert sine < 1e-12 and x @ seen > 0
        np.testing.assert_allclose(seated.mean(axis=0), np.mean(centres, axis=0), atol=1e-9)
        R = data.plate.placements[name].T_world_plate()[:3, :3]
        # z as close to world +z as x allows: z is the unit part of +z perpendicular to x
        z_best = np.array([0, 0, 1.0]) - R[2, 0] * R[:, 0]
        np.testing.assert_allclose(R[:, 2], z_best / np.linalg.norm(z_best), atol=1e-12)
    # the plate's seated points are the pattern, 50 mm apart, at every placement
    spacing = [np.linalg.norm(np.subtract(*data.plate.seated_points_world(n)))
               for n in PLACEMENTS["panda_6"]]
    np.testing.assert_allclose(spacing, 50.0, atol=1e-9)


def test_command_writes_files_that_load_and_identify(panda_file, panda, cli, tmp_path):
    data, plate_file = tmp_path / "data.csv", tmp_path / "plate.yaml"
    done = cli("import-sockets", mukca("data", "panda_6"), "--robot", panda_file, "--out",
               data, "--plate-out", plate_file)
    assert done.returncode == 0, done.stderr
    assert "199 touches of 2 holes at 3 placements" in done.stdout
    assert "outside the robot's joint limits" not in done.stdout
    plate = load_plate(plate_file)
    assert plate_file.read_text().startswith("# Written by optcal import-sockets")
    meas = load_measurements(data, panda, plate)
    assert len(meas) == 199 and meas.placements() == list(PLACEMENTS["panda_6"])
    expected = import_sockets(mukca("data", "panda_6"), panda)
    np.testing.assert_array_equal(meas.q, np.radians(expected.table[list(panda.joint_names)]
                                                     .to_numpy(float)))
    np.testing.assert_allclose(meas.q, expected.q, rtol=0, atol=1e-15)

    out = tmp_path / "calibrated.yaml"
    done = cli("identify", panda_file, data, "--plate", plate_file, "--out", out,
               "--no-leave-one-out")
    assert done.returncode == 0, done.stderr
    calibrated = load_robot(out)
    # the authors' consistency figure on the fitted placements: about 10 mm nominal, about
    # 0.2 mm calibrated (the seating spread of the real sockets)
    for robot, low, high in ((panda, 5.0, 15.0), (calibrated, 0.08, 0.3)):
        spread = []
        for _, _, rows in meas.groups():
            p = sphere_positions(robot, meas.q[rows])
            spread.append(np.linalg.norm(p - p.mean(axis=0), axis=1))
        assert low < np.mean(np.concatenate(spread)) < high


def test_degrees_and_spacing(panda, tmp_path):
    rows = raw_rows("panda_6", "front", 0)[:4]
    (tmp_path / "A").mkdir()
    np.savetxt(tmp_path / "A" / "hole_3.csv", np.degrees(rows), delimiter=",")
    np.savetxt(tmp_path / "A" / "hole_10.csv", np.degrees(rows[::-1]), delimiter=",")
    np.savetxt(tmp_path / "A" / "hole_3_pose.csv", np.ones((4, 7)), delimiter=",")
    (tmp_path / "A" / "comments.txt").write_text("not data\n")
    (tmp_path / "notes").mkdir()  # a folder without hole files is no placement
    data = import_sockets(tmp_path, panda, spacing=25.0, angle_unit=AngleUnit.DEG)
    assert data.outside_limits(panda) == 0
    # the same degrees read as radians: every row far outside the limits
    assert import_sockets(tmp_path, panda, angle_unit="rad").outside_limits(panda) == 8
    assert data.plate.holes == {"3": (0.0, 0.0, 0.0), "10": (25.0, 0.0, 0.0)}  # numeric order
    assert list(data.plate.placements) == ["A"]
    np.testing.assert_allclose(data.q[:4], rows, atol=1e-15)
    np.testing.assert_allclose(data.q[4:], rows[::-1], atol=1e-15)


def _layout(tmp_path: Path, text: str) -> Path:
    (tmp_path / "P").mkdir(parents=True)
    good = ",".join(["0.1"] * 7)
    (tmp_path / "P" / "hole_0.csv").write_text(f"{good}\n{good}\n")
    (tmp_path / "P" / "hole_1.csv").write_text(text)
    return tmp_path / "P" / "hole_1.csv"


GOOD = ",".join(["0.1"] * 7)


@pytest.mark.parametrize("text, line, words", [
    (f"{GOOD}\n0.1,0.2,0.3\n", 2, "3 values, the robot has 7 joints"),
    (f"{GOOD}\n\n{GOOD},0.5\n", 3, "8 values"),
    (f"{GOOD}\n0.1,0.2,x,0.1,0.1,0.1,0.1\n", 2, "value 3 ('x') is not a number"),
    (f"0.1,0.2,nan,0.1,0.1,0.1,0.1\n{GOOD}\n", 1, "not a finite number"),
    (f"{GOOD}\n0.1,0.2,0.3,inf,0.1,0.1,0.1\n", 2, "not a finite number"),
    ("\n\n", 1, "no configurations"),
])
def test_bad_rows_name_file_and_line(text, line, words, panda_file, cli, tmp_path):
    path = _layout(tmp_path / "in", text)
    out, plate = tmp_path / "data.csv", tmp_path / "plate.yaml"
    with pytest.raises(DataError) as caught:
        import_sockets(tmp_path / "in", load_robot(panda_file))
    assert caught.value.file == str(path) and caught.value.line == line
    assert words in caught.value.reason
    done = cli("import-sockets", tmp_path / "in", "--robot", panda_file, "--out", out,
               "--plate-out", plate)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1
    assert f"{path}, line {line}" in done.stderr
    assert not out.exists() and not plate.exists()


def test_missing_or_empty_layouts(panda_file, cli, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "other" / "P").mkdir(parents=True)
    (tmp_path / "other" / "P" / "hole_0_pose.csv").write_text(GOOD + "\n")
    out, plate = tmp_path / "data.csv", tmp_path / "plate.yaml"
    (tmp_path / "flat").mkdir()
    (tmp_path / "flat" / "hole_0.csv").write_text(GOOD + "\n")
    for folder, words in ((tmp_path / "missing", "folder not found"),
                          (tmp_path / "flat", "holds hole files itself"),
                          (tmp_path / "empty", "no placement folders"),
                          (tmp_path / "other", "no placement folders")):
        done = cli("import-sockets", folder, "--robot", panda_file, "--out", out,
                   "--plate-out", plate)
        assert done.returncode == 2 and words in done.stderr, done.stderr
        assert str(folder) in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
        assert not out.exists() and not plate.exists()
    with pytest.raises(DataError, match="spacing"):
        import_sockets(mukca("data", "panda_6"), load_robot(panda_file), spacing=0.0)


@pytest.mark.parametrize("urdf", ["urdf/panda.urdf", "calibrated_urdf/panda_3/panda.urdf",
                                  "calibrated_urdf/panda_6/panda.urdf"])
def test_imported_mdh_reproduces_the_urdf(urdf, panda):
    """The MDH file of each URDF (nominal and the authors' calibrated ones, whose joint
    origins move in all six directions) has the URDF's forward kinematics on every recorded
    configuration."""
    chain = load_urdf_chain(mukca(*urdf.split("/")), "panda_link0", "ball_link")
    robot = robot_from_chain(chain)
    q = np.concatenate([import_sockets(mukca("data", name), panda).q for name in PLACEMENTS])
    error = np.linalg.norm(sphere_positions(robot, q) - chain.positions(q), axis=1)
    assert error.max() < 1e-9
