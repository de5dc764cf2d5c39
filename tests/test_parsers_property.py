"""Property-based tests of the parsers: whatever the file holds, loading it either succeeds
with finite numbers or raises DataError, never another exception; and the command line turns
such errors into one line on standard error, with no output file."""

import copy
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from optcal.exceptions import DataError
from optcal.files.measurements import parse_measurements
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from tests.conftest import PLATE_PATH, SEED_TABLE, robot_path

ROBOT = load_robot(robot_path("paper-p5r"))
PLATE = load_plate(PLATE_PATH)
# OPTCAL_HYPOTHESIS_EXAMPLES=2000 for a longer hunt; the default keeps the suite fast
SETTINGS = settings(max_examples=int(os.environ.get("OPTCAL_HYPOTHESIS_EXAMPLES", 150)),
                    deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
WORKDIR = Path(tempfile.mkdtemp(prefix="optcal-hypothesis-"))

# ----------------------------------------------------------------- measurement files
COLUMNS = ["placement", "hole", "touch", "j1", "j2", "j3", "j4", "j5", "j6", "q1", "note",
           "j3", "", "x", "y", "z"]
cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**6, 10**6).map(str),
    st.sampled_from(["", " ", "nan", "NaN", "inf", "-Infinity", "1e999", "1_0", "0x1f",
                     "A", "B", "7", "1.0", '"', '""', '"a,b"', '"x\ny"', "\x00", "\ufeff1",
                     "-16,5095", "1,5", "1.234,5", ";", "\t", "1;2;3", "T1"]),
    st.text(max_size=6),
)


@st.composite
def measurement_texts(draw):
    header = draw(st.one_of(
        st.just(["hole", "touch", "j1", "j2", "j3", "j4", "j5", "j6"]),
        st.just(["placement", "hole", "j1", "j2", "j3", "j4", "j5", "j6"]),
        st.lists(st.sampled_from(COLUMNS), min_size=0, max_size=11),
    ))
    rows = draw(st.lists(st.lists(cells, min_size=0, max_size=len(header) + 2),
                         min_size=0, max_size=8))
    separator = draw(st.sampled_from([",", ",", ";", "\t"]))
    lines = [separator.join(header)] + [separator.join(r) for r in rows]
    if draw(st.booleans()):
        k = draw(st.integers(0, len(lines)))
        lines.insert(k, draw(st.sampled_from(["", "   ", ",,,", "#"])))
    return draw(st.sampled_from(["\n", "\r\n"])).join(lines)


@st.composite
def seed_table_mutations(draw):
    """The (valid) seed table with one cell replaced: close to good input."""
    lines = SEED_TABLE.read_text().splitlines()
    k = draw(st.integers(0, len(lines) - 1))
    fields = lines[k].split(",")
    j = draw(st.integers(0, len(fields) - 1))
    fields[j] = draw(cells)
    lines[k] = ",".join(fields)
    return "\n".join(lines) + "\n"


def _check_measurements(text):
    try:
        m = parse_measurements(text, ROBOT, "prop.csv", plate=PLATE)
    except DataError as exc:
        assert exc.file == "prop.csv"
        assert "\n" not in str(exc)
        return
    assert np.all(np.isfinite(m.q))
    assert len(m.q) == len(m.hole) == len(m.lines) == len(m.point) > 0
    touches = ~m.is_point
    assert set(m.hole[touches]) <= set(PLATE.holes) and set(m.hole[m.is_point]) <= {""}
    assert not np.isfinite(m.point[touches]).any()
    for placement in set(m.placement[m.is_point]):  # a placement holds one kind only
        assert all(pl != placement for pl, _, _ in m.groups())


@SETTINGS
@given(measurement_texts())
def test_any_measurement_text_gives_data_or_data_error(text):
    _check_measurements(text)


@SETTINGS
@given(seed_table_mutations())
def test_nearly_valid_measurement_files(text):
    _check_measurements(text)


@st.composite
def well_formed_tables(draw):
    """A valid measurement table (rows of cells, numbers as Python floats) with touches and,
    sometimes, instrument points and a text column."""
    points = draw(st.booleans())
    header = ["placement", "hole", "touch", *ROBOT.joint_names]
    note = draw(st.booleans())
    if note:
        header.append("note")
    if points:
        header += ["x", "y", "z"]
    numbers = st.one_of(st.floats(-1e6, 1e6, allow_nan=False), st.integers(-999, 999)
                        .map(float), st.floats(-1e-3, 1e-3, allow_nan=False))
    blocks = draw(st.lists(st.tuples(st.booleans(), st.integers(1, 3)), min_size=1,
                           max_size=4))
    rows = []
    for b, (is_point, count) in enumerate(blocks):
        is_point = is_point and points
        for k in range(count):
            row = [f"P{b}", "" if is_point else draw(st.sampled_from(PLATE.hole_ids)),
                   str(k + 1)] + [draw(numbers) for _ in ROBOT.joint_names]
            if note:  # text, no digits (a decimal-comma file reads "1,5" as a number)
                row.append(draw(st.text("ab ;,.\t\"'", max_size=5)))
            if points:
                row += [draw(numbers) for _ in range(3)] if is_point else ["", "", ""]
            rows.append(row)
    return header, rows


def _written(header, rows, separator, decimal, eol):
    """The table as text in a dialect (csv quoting where a cell needs it)."""
    import csv
    import io

    def cell(value):
        if isinstance(value, float):
            return repr(value).replace(".", decimal)
        return value

    out = io.StringIO()
    writer = csv.writer(out, delimiter=separator, lineterminator=eol)
    writer.writerow(header)
    for row in rows:
        writer.writerow([cell(v) for v in row])
    return out.getvalue()


@SETTINGS
@given(well_formed_tables(), st.sampled_from([(";", ","), (";", "."), ("\t", "."),
                                              ("\t", ",")]),
       st.sampled_from(["\n", "\r\n"]))
def test_every_dialect_reads_the_numbers_of_its_plain_csv(table, dialect, eol):
    header, rows = table
    plain = parse_measurements(_written(header, rows, ",", ".", "\n"), ROBOT, "plain.csv",
                               plate=PLATE)
    other = parse_measurements(_written(header, rows, *dialect, eol), ROBOT, "other.csv",
                               plate=PLATE)
    assert other.q.tobytes() == plain.q.tobytes()
    np.testing.assert_array_equal(other.point, plain.point)
    np.testing.assert_array_equal(other.touch, plain.touch)
    assert list(other.hole) == list(plain.hole) and list(other.placement) == \
        list(plain.placement)
    assert list(other.lines) == list(plain.lines)
    assert other.table.equals(plain.table)  # numbers written back with a decimal point


# ----------------------------------------------------------------- one pasted reading
@st.composite
def readings(draw):
    """(text, values, n): joint values pasted in one of the accepted forms."""
    values = draw(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=7))
    separator, decimal = draw(st.sampled_from([(",", "."), (", ", "."), (" ", "."),
                                               (";", "."), (";", ","), ("\t", "."),
                                               ("\t", ","), (" ", ","), ("; ", ",")]))
    text = separator.join(repr(v).replace(".", decimal) for v in values)
    if draw(st.booleans()) and separator.strip() == ",":
        text = f"[{text}]"
    return text, values


@SETTINGS
@given(readings())
def test_pasted_readings_read_their_numbers(case):
    from optcal.capture.readings import parse_joint_text

    text, values = case
    assert parse_joint_text(text, len(values)) == tuple(values)


@SETTINGS
@given(st.one_of(st.text(max_size=30), st.lists(cells, max_size=8).map(",".join),
                 st.lists(cells, max_size=8).map(";".join)), st.integers(1, 7))
def test_any_pasted_text_gives_numbers_or_a_one_line_error(text, n):
    from optcal.capture.readings import ReadingError, parse_joint_text

    try:
        values = parse_joint_text(text, n)
    except ReadingError as exc:
        assert "\n" not in str(exc)
        return
    assert len(values) == n and all(math.isfinite(v) for v in values)


# ----------------------------------------------------------------- robot and plate files
yaml_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-1000, 1000),
              st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
              st.sampled_from(["revolute", "prismatic", "deg", "rad", "mm"])),
    lambda children: st.one_of(st.lists(children, max_size=4),
                               st.dictionaries(st.text(max_size=4), children, max_size=3)),
    max_leaves=8)

GOOD_ROBOT = yaml.safe_load(robot_path("paper-p5r").read_text())
GOOD_PLATE = yaml.safe_load(PLATE_PATH.read_text())


def _paths(doc, prefix=()):
    """Every key path of a nested document."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for key, value in doc.items():
            out += _paths(value, prefix + (key,))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            out += _paths(value, prefix + (i,))
    return out


@st.composite
def mutated_docs(draw, good):
    doc = copy.deepcopy(good)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if draw(st.booleans()) and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(yaml_values)
    return yaml.safe_dump(doc)


raw_yaml = st.one_of(st.text(max_size=40), st.sampled_from(
    ["", "{", "[1, 2", "joints: !!python/object:os.system ls", "a: b: c", "- - -", "\t:",
     "holes: {1: [0, 0, 0]}\nprobe: {sphere_diameter: 6, hole_diameter: 4, max_tilt: 60}"]))


def _write(text):
    path = WORKDIR / "prop.yaml"
    path.write_bytes(text.encode("utf-8", errors="replace"))
    return path


@SETTINGS
@given(st.one_of(mutated_docs(GOOD_ROBOT), raw_yaml))
def test_any_robot_file_gives_robot_or_data_error(text):
    path = _write(text)
    try:
        robot = load_robot(path)
    except DataError as exc:
        assert exc.file == str(path) and "\n" not in str(exc)
        return
    assert robot.n_joints >= 1
    assert np.all(np.isfinite(robot.parameters()))


@SETTINGS
@given(st.one_of(mutated_docs(GOOD_PLATE), raw_yaml))
def test_any_plate_file_gives_plate_or_data_error(text):
    path = _write(text)
    try:
        plate = load_plate(path)
    except DataError as exc:
        assert exc.file == str(path) and "\n" not in str(exc)
        return
    assert plate.holes and plate.placements
    limit = 90 - math.degrees(math.asin(plate.hole_diameter / plate.sphere_diameter))
    assert 0 <= math.degrees(plate.max_tilt) <= limit + 1e-12


# ----------------------------------------------------------------- the command line
CLI_CASES = {
    "nan joint value": ("data", SEED_TABLE.read_text().replace("63.80", "nan", 1)),
    "duplicated column": ("data", SEED_TABLE.read_text().replace("j4,j5", "j3,j5", 1)),
    "unknown joint type": ("robot", robot_path("paper-p5r").read_text()
                           .replace("type: revolute", "type: helical", 1)),
    "robot not YAML": ("robot", "joints: [{name: j1,\n"),
}


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_fk_on_malformed_files_fails_cleanly(case, cli, tmp_path):
    which, text = CLI_CASES[case]
    robot, data = tmp_path / "robot.yaml", tmp_path / "data.csv"
    robot.write_text(robot_path("paper-p5r").read_text())
    data.write_text(SEED_TABLE.read_text())
    (robot if which == "robot" else data).write_text(text)
    out = tmp_path / "out.csv"
    proc = cli("fk", robot, data, "--out", out)
    assert proc.returncode != 0
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert str(robot if which == "robot" else data) in lines[0]
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv", "robot.yaml"]
