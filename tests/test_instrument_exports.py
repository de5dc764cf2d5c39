"""optcal import-points: the IPA layout on the real files (stale repeats named and left out),
any layout through a column map with units, and bad input named by file, line and column
with nothing written."""

from __future__ import annotations

import numpy as np
import pytest

from optcal.exceptions import DataError
from optcal.files.instrument_exports import import_points, parse_map
from optcal.files.measurements import parse_measurements
from optcal.model.robot import load_robot
from tests.conftest import REPO

IPA = REPO / "datasets" / "ipa_ur10"
SERIES_B = IPA / "Series_B" / "measurements_joint_configurations.csv"


def test_ipa_series_b_reads_with_its_two_stale_repeats_left_out():
    imported = import_points(SERIES_B.read_text(), str(SERIES_B), layout="ipa",
                             placement="B")
    assert [e["line"] for e in imported.left_out] == [534, 1065]
    assert all("stale repeat" in e["reason"] for e in imported.left_out)
    assert len(imported.rows) == 1495 - 2
    robot = load_robot(IPA / "ur10.yaml")
    meas = parse_measurements(imported.csv_text(), robot)
    assert meas.has_orientation.all() and np.isfinite(meas.sigma).all()
    # line 2 of the export: joints in rad written in deg, the angles passed through
    assert meas.q[0, 0] == pytest.approx(-3.14159)
    first = SERIES_B.read_text().splitlines()[1].split(";")
    header = SERIES_B.read_text().splitlines()[0].split(";")
    rx = float(first[header.index("measurement_rx")].replace(",", "."))
    assert imported.rows[0][imported.columns.index("rx")] == repr(rx)
    kept = import_points(SERIES_B.read_text(), str(SERIES_B), layout="ipa", keep_all=True)
    assert len(kept.rows) == 1495 and [e["line"] for e in kept.flagged] == [534, 1065]
    strict = import_points(SERIES_B.read_text(), str(SERIES_B), layout="ipa",
                           max_std_mm=0.05)
    assert any("position 1-sigma" in e["reason"] for e in strict.left_out)


EXPORT = ("X [m];Y [m];Z [m];q0;q1;q2;q3;A1;A2;A3;A4;A5;A6\n"
          "0,1;0,2;0,3;1;0;0;0;10;20;30;40;50;60\n"
          "0,4;0,5;0,6;0,7071067811865476;0,7071067811865476;0;0;11;21;31;41;51;61\n")
MAP = ["x=X [m]", "y=Y [m]", "z=Z [m]", "qw=q0", "qx=q1", "qy=q2", "qz=q3",
       *[f"j{k}=A{k}" for k in range(1, 7)]]


def test_a_column_map_with_units_reads_any_layout(industrial):
    imported = import_points(EXPORT, "e.csv", column_map=parse_map(MAP), length_unit="m",
                             angle_unit="deg")
    meas = parse_measurements(imported.csv_text(), industrial)
    assert meas.point[1].tolist() == pytest.approx([400.0, 500.0, 600.0])
    assert np.degrees(meas.q[1]).tolist() == pytest.approx([11, 21, 31, 41, 51, 61])
    R = meas.rotation[1]  # 90 deg about x
    assert R == pytest.approx(np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]), abs=1e-12)


@pytest.mark.parametrize("text, column, words", [
    (EXPORT.replace("0,5;", "abc;"), "Y [m]", "not a number"),
    (EXPORT.replace("0,5;", ";"), "Y [m]", "empty"),
    (EXPORT.replace("0,7071067811865476;0,7071067811865476", "0,8;0,7"), "q0", "length"),
])
def test_bad_cells_name_file_line_and_column(text, column, words):
    with pytest.raises(DataError) as err:
        import_points(text, "e.csv", column_map=parse_map(MAP))
    message = str(err.value)
    assert "e.csv" in message and "line 3" in message and f"'{column}'" in message
    assert words in message


def test_a_missing_source_column_or_a_bad_map_is_named():
    with pytest.raises(DataError, match=r"line 1.*'A7'"):
        import_points(EXPORT, "e.csv", column_map=parse_map(MAP + ["j7=A7"]))
    with pytest.raises(DataError, match="COLUMN=SOURCE"):
        parse_map(["x"])
    with pytest.raises(DataError, match="qx, qy, qz go together|qw, qx, qy, qz go together"):
        import_points(EXPORT, "e.csv", column_map=parse_map(MAP[:4] + MAP[7:]))


def test_the_command_writes_nothing_on_bad_input_and_names_what_it_left_out(tmp_path, cli):
    bad = tmp_path / "bad.csv"
    bad.write_text(EXPORT.replace("0,5;", "abc;"))
    out = tmp_path / "out.csv"
    done = cli("import-points", bad, "--out", out, "--map", *MAP, "--length-unit", "m")
    assert done.returncode == 2 and not out.exists()
    assert len(done.stderr.strip().splitlines()) == 1 and "line 3" in done.stderr
    good = tmp_path / "good.csv"
    good.write_text(EXPORT + EXPORT.splitlines()[2].replace(";11;", ";12;") + "\n")
    done = cli("import-points", good, "--out", out, "--map", *MAP, "--length-unit", "m",
               "--placement", "S1")
    assert done.returncode == 0, done.stderr
    assert "left out line 4: stale repeat" in done.stdout
    assert out.read_text().splitlines()[1].startswith("S1,100.0,200.0,300.0,")
