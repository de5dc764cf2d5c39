"""Plate files: exact round trips, the seated-centre geometry, and every kind of bad input."""

import copy
import math

import numpy as np
import pytest
import yaml

from optcal.exceptions import DataError
from optcal.files.plate import hole_id, load_plate, plate_from_dict, plate_to_yaml, save_plate
from tests.conftest import PLATE_PATH


def test_bundled_plate(plate):
    assert plate.hole_ids == ("1", "2", "3", "4", "5", "6")
    assert set(plate.placements) == {"A", "B"}
    assert plate.seat_height == pytest.approx(math.sqrt(9 - 4))
    assert plate.max_tilt == pytest.approx(math.radians(40))
    pts = plate.seated_points_plate()
    np.testing.assert_allclose(pts[1] - pts[0], [60, 0, 0])
    np.testing.assert_allclose(pts[:, 2], math.sqrt(5))
    world = plate.seated_points_world("A")
    # 30 deg about z: hole 2 lies 60 mm along the rotated x axis
    np.testing.assert_allclose(world[1] - world[0], [60 * math.cos(math.pi / 6),
                                                     60 * math.sin(math.pi / 6), 0], atol=1e-12)
    np.testing.assert_allclose(world[0], [300, -200, 100 + math.sqrt(5)], atol=1e-12)
    assert sorted(plate.adjacent_pairs()) == [("1", "2"), ("1", "4"), ("2", "3"), ("2", "5"),
                                             ("3", "6"), ("4", "5"), ("5", "6")]


def test_round_trip_is_exact(plate, tmp_path):
    out = tmp_path / "p.yaml"
    save_plate(plate, out)
    again = load_plate(out)
    assert again == plate
    assert plate_to_yaml(again) == out.read_text()
    assert "rpy: [0.0, 0.0, 30.0]" in out.read_text()


def test_random_plates_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(8)
    for trial in range(30):
        doc = {"name": f"p{trial}",
               "holes": {f"h{k}": rng.uniform(-200, 200, 3).tolist() for k in range(7)},
               "probe": {"sphere_diameter": 8.0, "hole_diameter": float(rng.uniform(1, 7)),
                         "max_tilt": float(rng.uniform(0, 20))},
               "placements": {f"P{k}": {"xyz": rng.uniform(-900, 900, 3).tolist(),
                                        "rpy": rng.uniform(-180, 180, 3).tolist()}
                              for k in range(3)}}
        plate = plate_from_dict(doc, "p.yaml")
        save_plate(plate, tmp_path / "p.yaml")
        assert load_plate(tmp_path / "p.yaml") == plate


def test_hole_ids_compare_as_text():
    assert hole_id(1) == hole_id(1.0) == hole_id("1") == hole_id("1.0") == hole_id(" 1 ") == "1"
    assert hole_id("A3") == "A3"
    assert hole_id(2.5) == "2.5"
    assert hole_id("nan") == "nan" and hole_id("inf") == "inf"
    doc = yaml.safe_load(PLATE_PATH.read_text())
    doc["holes"] = {1: [0, 0, 0], "1.0": [1, 0, 0]}
    with pytest.raises(DataError, match="duplicated hole id"):
        plate_from_dict(doc, "dup.yaml")


def test_max_tilt_limit_follows_the_probe():
    doc = yaml.safe_load(PLATE_PATH.read_text())
    limit = 90 - math.degrees(math.asin(2.0 / 3.0))  # 48.19 deg for a 6 mm sphere, 4 mm hole
    doc["probe"]["max_tilt"] = limit - 1e-9
    assert plate_from_dict(doc, "ok.yaml").max_tilt == pytest.approx(math.radians(limit))
    doc["probe"]["max_tilt"] = limit + 1e-6
    with pytest.raises(DataError, match="48.2") as err:
        plate_from_dict(doc, "tilt.yaml")
    assert err.value.key == "probe.max_tilt"
    doc["probe"]["hole_diameter"] = 2.0  # a smaller hole allows more tilt (70.5 deg)
    doc["probe"]["max_tilt"] = 70.0
    assert plate_from_dict(doc, "ok.yaml").max_tilt == pytest.approx(math.radians(70))


GOOD = yaml.safe_load(PLATE_PATH.read_text())


def _with(path, value):
    doc = copy.deepcopy(GOOD)
    target = doc
    for key in path[:-1]:
        target = target[key]
    if value is Ellipsis:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return yaml.safe_dump(doc)


BAD_TEXTS = {
    "empty": ("", None),
    "not yaml": ("holes: {1: [0, 0\nprobe: [", None),
    "not a mapping": ("just text", None),
    "no holes": (_with(("holes",), ...), "holes"),
    "empty holes": (_with(("holes",), {}), "holes"),
    "hole not a vector": (_with(("holes", 1), 5), "holes.1"),
    "hole non-numeric": (_with(("holes", 2), [0, "x", 0]), "holes.2[1]"),
    "hole with inf": (_with(("holes", 2), [0, float("inf"), 0]), "holes.2[1]"),
    "no probe": (_with(("probe",), ...), "probe"),
    "probe not a mapping": (_with(("probe",), 6), "probe"),
    "no sphere diameter": (_with(("probe", "sphere_diameter"), ...), "probe.sphere_diameter"),
    "no max tilt": (_with(("probe", "max_tilt"), ...), "probe.max_tilt"),
    "text max tilt": (_with(("probe", "max_tilt"), "forty"), "probe.max_tilt"),
    "tilt above 90 - asin(r/R)": (_with(("probe", "max_tilt"), 48.3), "probe.max_tilt"),
    "negative tilt": (_with(("probe", "max_tilt"), -1), "probe.max_tilt"),
    "hole larger than sphere": (_with(("probe", "hole_diameter"), 7.0), "probe.hole_diameter"),
    "zero sphere": (_with(("probe", "sphere_diameter"), 0), "probe.sphere_diameter"),
    "no placements": (_with(("placements",), ...), "placements"),
    "empty placements": (_with(("placements",), {}), "placements"),
    "placement not a mapping": (_with(("placements", "A"), [1, 2, 3]), "placements.A"),
    "placement without xyz": (_with(("placements", "A"), {"rpy": [0, 0, 0]}),
                              "placements.A.xyz"),
    "placement bad rpy": (_with(("placements", "B", "rpy"), [0, "a", 0]),
                          "placements.B.rpy[1]"),
}


@pytest.mark.parametrize("case", list(BAD_TEXTS))
def test_bad_plate_files_name_file_and_key(case, tmp_path):
    text, key = BAD_TEXTS[case]
    path = tmp_path / "bad_plate.yaml"
    path.write_text(text)
    with pytest.raises(DataError) as err:
        load_plate(path)
    assert err.value.file == str(path)
    assert str(path) in str(err.value)
    assert err.value.key == key
    assert "\n" not in str(err.value)


def test_missing_plate_file(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_plate(tmp_path / "none.yaml")


def _brute_force_pairs(plate):
    """The adjacent pairs by the definition: every pair along an axis, no hole between."""
    ids = plate.hole_ids
    pts = np.array([plate.holes[h] for h in ids], dtype=float)
    pairs = []
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            delta = pts[j] - pts[i]
            for axis in range(2):
                other = [k for k in range(3) if k != axis]
                if np.allclose(delta[other], 0.0, atol=1e-9) and abs(delta[axis]) > 1e-9:
                    lo, hi = sorted((pts[i][axis], pts[j][axis]))
                    if not any(k not in (i, j)
                               and np.allclose((pts[k] - pts[i])[other], 0.0, atol=1e-9)
                               and lo < pts[k][axis] < hi for k in range(len(ids))):
                        pairs.append((ids[i], ids[j]))
    return pairs


def test_adjacent_pairs_by_sorting_match_the_definition():
    from dataclasses import replace

    rng = np.random.default_rng(4)
    base = load_plate(PLATE_PATH)
    for _ in range(20):
        nx, ny = rng.integers(1, 7, size=2)
        cells = [(x, y) for x in range(nx) for y in range(ny) if rng.random() > 0.3]
        order = rng.permutation(len(cells))
        holes = {f"h{k}": (25.0 * cells[i][0], 40.0 * cells[i][1], 0.0)
                 for k, i in enumerate(order)}
        if not holes:
            continue
        plate = replace(base, holes=holes)
        assert plate.adjacent_pairs() == _brute_force_pairs(plate)


def test_faces_parse_round_trip_and_world_plane(tmp_path):
    """A plate's faces: unit normals, the resting sphere's plane in the world, written back."""
    import numpy as np

    from optcal.files.plate import load_plate, plate_to_yaml

    path = tmp_path / "plate.yaml"
    path.write_text(
        "holes: {1: [0, 0, 0], 2: [60, 0, 0]}\n"
        "probe: {sphere_diameter: 6, hole_diameter: 4, max_tilt: 30}\n"
        "placements: {A: {xyz: [400, 0, 100], rpy: [90, 0, 0]}}\n"
        "faces:\n  top: {point: [0, 0, 0], normal: [0, 0, 2]}\n"
        "  side: {point: [0, -20, -10], normal: [0, -1, 0]}\n")
    plate = load_plate(path)
    assert plate.faces["top"].normal == (0.0, 0.0, 1.0)
    n, d = plate.face_plane_world("top", "A")
    np.testing.assert_allclose(n, [0, -1, 0], atol=1e-12)  # plate z -> world -y after Rx(90)
    assert abs(d - (3.0 + n @ np.array([400, 0, 100]))) < 1e-12
    again = tmp_path / "again.yaml"
    again.write_text(plate_to_yaml(plate))
    assert load_plate(again).faces == plate.faces


def test_face_errors_name_the_key(tmp_path):
    import pytest

    from optcal.exceptions import DataError
    from optcal.files.plate import load_plate

    base = ("holes: {1: [0, 0, 0]}\nprobe: {sphere_diameter: 6, hole_diameter: 4, "
            "max_tilt: 30}\nplacements: {A: {xyz: [400, 0, 100]}}\n")
    for faces, key in (("faces: {top: {point: [0, 0, 0]}}", "faces.top.normal"),
                       ("faces: {top: {point: [0, 0, 0], normal: [0, 0, 0]}}",
                        "faces.top.normal"),
                       ("faces: {top: {point: [0, 0], normal: [0, 0, 1]}}", "faces.top.point"),
                       ("faces: {top: {pont: [0, 0, 0], normal: [0, 0, 1]}}", "pont")):
        path = tmp_path / "p.yaml"
        path.write_text(base + faces + "\n")
        with pytest.raises(DataError, match=key.replace(".", r"\.")):
            load_plate(path)
