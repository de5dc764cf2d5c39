"""optcal.validate and ``optcal validate``: figures against an independent computation."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest

from optcal.files.urdf import load_urdf_chain
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from optcal.validate import iso_repeatability, repeated_poses
from tests.conftest import run_cli
from tests.pdf_tools import page_texts
from tests.test_sockets import PLACEMENTS, mukca, raw_rows

HOLES = ("0", "1")
SPACING = 50.0  # mm, import-sockets' default hole spacing


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict:
    """The nominal Panda (import-urdf) and panda_3's data and plate (import-sockets)."""
    d = tmp_path_factory.mktemp("validate")
    out = {"robot": d / "panda.yaml", "data": d / "p3.csv", "plate": d / "p3plate.yaml"}
    done = run_cli("import-urdf", mukca("urdf", "panda.urdf"), "--base", "panda_link0",
                   "--tip", "ball_link", "--out", out["robot"])
    assert done.returncode == 0, done.stderr
    done = run_cli("import-sockets", mukca("data", "panda_3"), "--robot", out["robot"],
                   "--out", out["data"], "--plate-out", out["plate"])
    assert done.returncode == 0, done.stderr
    out["dir"] = d
    return out


def expected_touch_figures(urdf: Path, robot_name: str, base: str = "panda_link0",
                           tip: str = "ball_link") -> dict:
    """Consistency and spacing error per placement, from the raw recordings and Pinocchio's
    forward kinematics of the URDF (nothing of optcal's reading or MDH model)."""
    chain = load_urdf_chain(urdf, base, tip)
    out, all_d, all_s = {}, [], []
    for placement in PLACEMENTS[robot_name]:
        means, dists = [], []
        for hole in range(2):
            p = chain.positions(raw_rows(robot_name, placement, hole))
            m = p.mean(axis=0)
            means.append(m)
            dists += [float(np.sqrt(np.sum((x - m) ** 2))) for x in p]
        spacing = abs(float(np.sqrt(np.sum((means[0] - means[1]) ** 2))) - SPACING)
        out[placement] = (sum(dists) / len(dists), spacing)
        all_d += dists
        all_s.append(spacing)
    out["overall"] = (sum(all_d) / len(all_d), sum(all_s) / len(all_s))
    return out


@pytest.mark.parametrize("robot_name", sorted(PLACEMENTS))
def test_mukca_nominal_and_authors_calibration(files, robot_name, tmp_path):
    if robot_name == "panda_3":
        data, plate = files["data"], files["plate"]
    else:
        data, plate = tmp_path / "d.csv", tmp_path / "plate.yaml"
        done = run_cli("import-sockets", mukca("data", robot_name), "--robot", files["robot"],
                       "--out", data, "--plate-out", plate)
        assert done.returncode == 0, done.stderr
    calibrated = mukca("calibrated_urdf", robot_name, "panda_calibrated.urdf")
    out = tmp_path / "v.json"
    done = run_cli("validate", files["robot"], calibrated, data, "--plate", plate,
                   "--base", "panda_link0", "--tip", "ball_link", "--json", out)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert [m["model"] for m in doc["models"]] == [str(files["robot"]), str(calibrated)]
    for model, urdf in zip(doc["models"], (mukca("urdf", "panda.urdf"), calibrated),
                           strict=True):
        want = expected_touch_figures(urdf, robot_name)
        assert list(model["placements"]) == list(PLACEMENTS[robot_name])
        for name, (consistency, spacing) in want.items():
            got = model["overall"] if name == "overall" else model["placements"][name]
            assert got["consistency_mm"] == pytest.approx(consistency, abs=1e-6), name
            assert got["spacing_error_mm"] == pytest.approx(spacing, abs=1e-6), name
    nominal, authors = (m["overall"]["consistency_mm"] for m in doc["models"])
    assert authors < nominal / 5  # the authors' calibration is far more consistent
    lines = done.stdout.splitlines()
    assert lines[0].split()[:2] == ["placement", "figure"]
    assert any(ln.startswith("overall") and "consistency" in ln for ln in lines)


def test_robot_file_needs_no_urdf_links_and_urdf_does(files):
    done = run_cli("validate", files["robot"], files["data"])
    assert done.returncode == 0, done.stderr
    assert "spacing" not in done.stdout  # no plate, no spacing figure
    done = run_cli("validate", mukca("urdf", "panda.urdf"), files["data"])
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "--base" in done.stderr


def test_max_error_exit_codes_and_report(files):
    pdf, js = files["dir"] / "v.pdf", files["dir"] / "m.json"
    calibrated = mukca("calibrated_urdf", "panda_3", "panda_calibrated.urdf")
    common = ("--plate", files["plate"], "--base", "panda_link0", "--tip", "ball_link")
    done = run_cli("validate", calibrated, files["robot"], files["data"], *common,
                   "--max-error", "1", "--json", js, "--report", pdf)
    assert done.returncode == 0, done.stderr
    assert json.loads(js.read_text())["accepted"] is True
    text = page_texts(pdf)
    assert "ACCEPTED" in text[0] and "frontcenter" in text[0]
    assert any("Consistency per hole" in t for t in text[1:])
    js.unlink()
    pdf.unlink()
    done = run_cli("validate", files["robot"], calibrated, files["data"], *common,
                   "--max-error", "1", "--json", js, "--report", pdf)
    assert done.returncode == 3, done.stderr
    assert js.exists() and pdf.exists()  # written before the verdict's exit code
    assert "REJECTED" in page_texts(pdf)[0]
    done = run_cli("validate", files["robot"], files["data"], "--max-error", "-1")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    done = run_cli("validate", files["robot"], files["dir"] / "missing.csv")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    done = run_cli("validate", files["data"])  # no model
    assert done.returncode == 2 and "MODEL" in done.stderr


def test_models_must_share_the_joints(files, tmp_path):
    doc = files["robot"].read_text()
    three = tmp_path / "other.yaml"
    run = run_cli("import-urdf", mukca("urdf", "panda.urdf"), "--base", "panda_link0",
                  "--tip", "panda_link6", "--out", three)
    assert run.returncode == 0, run.stderr
    done = run_cli("validate", files["robot"], three, files["data"])
    assert done.returncode == 2 and "joints" in done.stderr, done.stderr
    assert doc == files["robot"].read_text()


def test_warns_when_the_model_was_fitted_on_the_data(files, tmp_path):
    from optcal.model.robot import save_robot
    from optcal.validate import file_sha256

    robot = load_robot(files["robot"])
    fitted = tmp_path / "fitted.yaml"
    save_robot(robot, fitted, {"dataset": "elsewhere/other.csv",
                               "dataset_sha256": file_sha256(files["data"])})
    done = run_cli("validate", fitted, files["data"])
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr and "fitted on" in done.stderr
    done = run_cli("validate", files["robot"], files["data"])
    assert "warning" not in done.stderr


def test_optcal_calibration_scored_and_warned_about(files, tmp_path):
    """identify writes which data it used (name and SHA-256); validate warns on that data,
    and its figures agree with Pinocchio on the calibration exported as a URDF (geometry
    only: a URDF holds no joint terms)."""
    cal, urdf, out = tmp_path / "cal.yaml", tmp_path / "cal.urdf", tmp_path / "v.json"
    done = run_cli("identify", files["robot"], files["data"], "--plate", files["plate"],
                   "--out", cal, "--terms", "none")
    assert done.returncode == 0, done.stderr
    assert load_robot(cal).calibration["dataset_sha256"]
    done = run_cli("export-urdf", cal, "--out", urdf)
    assert done.returncode == 0, done.stderr
    done = run_cli("validate", cal, files["data"], "--plate", files["plate"], "--json", out)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("\n") == 1 and "fitted on" in done.stderr
    got = json.loads(out.read_text())["models"][0]
    for name, (consistency, spacing) in expected_touch_figures(
            urdf, "panda_3", "base_link", "probe_tip").items():
        figs = got["overall"] if name == "overall" else got["placements"][name]
        assert figs["consistency_mm"] == pytest.approx(consistency, abs=1e-6), name
        assert figs["spacing_error_mm"] == pytest.approx(spacing, abs=1e-6), name
    other = tmp_path / "other.csv"  # other data: no warning
    other.write_text(files["data"].read_text().replace(",1,", ",1,", 1) + "\n")
    done = run_cli("validate", cal, other)
    assert done.returncode == 0 and "warning" not in done.stderr, done.stderr


# --------------------------------------------------------------------- points
def _rigid_fit(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """source moved by the least-squares rigid motion onto target (Horn's quaternion)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    S = (source - cs).T @ (target - ct)
    N = np.array([
        [S[0, 0] + S[1, 1] + S[2, 2], S[1, 2] - S[2, 1], S[2, 0] - S[0, 2], S[0, 1] - S[1, 0]],
        [S[1, 2] - S[2, 1], S[0, 0] - S[1, 1] - S[2, 2], S[0, 1] + S[1, 0], S[2, 0] + S[0, 2]],
        [S[2, 0] - S[0, 2], S[0, 1] + S[1, 0], -S[0, 0] + S[1, 1] - S[2, 2], S[1, 2] + S[2, 1]],
        [S[0, 1] - S[1, 0], S[2, 0] + S[0, 2], S[1, 2] + S[2, 1], -S[0, 0] - S[1, 1] + S[2, 2]]])
    w, v = np.linalg.eigh(N)
    q0, qx, qy, qz = v[:, np.argmax(w)]
    R = np.array([[q0**2 + qx**2 - qy**2 - qz**2, 2 * (qx*qy - q0*qz), 2 * (qx*qz + q0*qy)],
                  [2 * (qx*qy + q0*qz), q0**2 - qx**2 + qy**2 - qz**2, 2 * (qy*qz - q0*qx)],
                  [2 * (qx*qz - q0*qy), 2 * (qy*qz + q0*qx), q0**2 - qx**2 - qy**2 + qz**2]])
    return (source - cs) @ R.T + ct


@pytest.fixture(scope="module")
def points(tmp_path_factory):
    """A simulated tracker file of 2 set-ups, with the first set-up's first pose measured
    three more times (noisy repeats)."""
    d = tmp_path_factory.mktemp("points")
    robot = Path(__file__).resolve().parents[1] / "optcal" / "data" / "robots"
    nominal = sorted(robot.glob("*.yaml"))[0]
    raw, truth = d / "raw.csv", d / "true.yaml"
    done = run_cli("simulate", nominal, "--points", "30", "--instruments", "2", "--out", raw,
                   "--truth", truth, "--seed", "3")
    assert done.returncode == 0, done.stderr
    with raw.open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    ix = [header.index(c) for c in "xyz"]
    rng = np.random.default_rng(1)
    extra = []
    for _ in range(3):
        r = list(body[0])
        for k in ix:
            r[k] = repr(float(r[k]) + rng.normal(0, 0.05))
        extra.append(r)
    data = d / "points.csv"
    with data.open("w", newline="") as f:
        csv.writer(f).writerows([header, body[0], *extra, *body[1:]])
    return {"nominal": nominal, "truth": truth, "data": data, "dir": d}


def test_points_rms_max_ap_rp(points):
    from optcal.files.measurements import load_measurements

    out = points["dir"] / "p.json"
    done = run_cli("validate", points["nominal"], points["truth"], points["data"],
                   "--json", out)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    for model, file in zip(doc["models"], (points["nominal"], points["truth"]), strict=True):
        robot = load_robot(file)
        meas = load_measurements(points["data"], robot, hole_required=False)
        pos = sphere_positions(robot, meas.q)
        residuals = []
        for name in ("T1", "T2"):
            rows = np.flatnonzero(meas.placement == name)
            fitted = _rigid_fit(meas.point[rows], pos[rows])
            r = np.sqrt(np.sum((fitted - pos[rows]) ** 2, axis=1))
            got = model["placements"][name]
            assert got["points"] == len(rows)
            assert got["rms_mm"] == pytest.approx(np.sqrt(np.mean(r ** 2)), abs=1e-6)
            assert got["max_mm"] == pytest.approx(r.max(), abs=1e-6)
            residuals.append(r)
            if name == "T1":  # rows 0..3 are one pose
                cluster = fitted[:4]
                centre = cluster.mean(axis=0)
                ap = np.sqrt(np.sum((centre - pos[rows][0]) ** 2))
                dist = np.sqrt(np.sum((cluster - centre) ** 2, axis=1))
                rp = dist.mean() + 3 * np.sqrt(np.sum((dist - dist.mean()) ** 2) / 3)
                assert got["repeated_poses"] == 1
                assert got["ap_mm"] == pytest.approx(ap, abs=1e-6)
                assert got["rp_mm"] == pytest.approx(rp, abs=1e-6)
            else:
                assert "ap_mm" not in got
        r = np.concatenate(residuals)
        assert model["overall"]["rms_mm"] == pytest.approx(np.sqrt(np.mean(r ** 2)), abs=1e-6)
    truth_rms = doc["models"][1]["overall"]["rms_mm"]
    assert truth_rms < doc["models"][0]["overall"]["rms_mm"]
    done = run_cli("validate", points["truth"], points["data"], "--max-error",
                   f"{truth_rms / 10:g}")
    assert done.returncode == 3 and "FAILED" in done.stdout


def test_repeated_poses_and_iso_repeatability():
    q = np.array([[0, 1], [2, 3], [0, 1 + 1e-9], [2, 3], [5, 5]], dtype=float)
    assert [g.tolist() for g in repeated_poses(q)] == [[0, 2], [1, 3]]
    cluster = np.array([[0, 0, 0], [2, 0, 0], [1, 1, 0], [1, -1, 0]], dtype=float)
    assert iso_repeatability(cluster) == pytest.approx(1.0)  # every l = 1, S_l = 0


def test_five_thousand_touches_under_a_second(files, tmp_path):
    with files["data"].open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    big = tmp_path / "big.csv"
    with big.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        n = 0
        while n < 5000:
            for r in body:
                w.writerow([r[0], r[1], str(n + 1), *r[3:]])
                n += 1
    start = time.perf_counter()
    done = run_cli("validate", files["robot"], big, "--plate", files["plate"])
    elapsed = time.perf_counter() - start
    assert done.returncode == 0, done.stderr
    print(f"validate of {n} touches: {elapsed:.3f} s whole process")
    assert elapsed < 3.0  # the target is 1 s; a shared test machine gets slack


def test_identify_holds_a_placement_out_and_validate_knows_it(tmp_path):
    """``identify --hold-out B`` fits placement A only and says so in the result and the
    robot file; validate on the same file warns about A alone, naming B as held out."""
    from tests.conftest import PLATE_PATH, robot_path

    robot, data = robot_path("industrial6r"), tmp_path / "data.csv"
    assert run_cli("simulate", robot, PLATE_PATH, "--out", data, "--truth",
                   tmp_path / "true.yaml", "--seed", "3").returncode == 0
    cal, result = tmp_path / "cal.yaml", tmp_path / "r.json"
    run = run_cli("identify", robot, data, "--plate", PLATE_PATH, "--out", cal, "--json",
                  result, "--hold-out", "B")
    assert run.returncode == 0, run.stderr
    doc = json.loads(result.read_text())
    assert doc["data"]["held_out"] == ["B"] and doc["data"]["plate_placements"] == ["A"]
    assert load_robot(cal).calibration["held_out"] == ["B"]
    run = run_cli("validate", cal, data, "--plate", PLATE_PATH)
    assert run.returncode == 0, run.stderr
    assert "(placements A)" in run.stderr and "held out: B" in run.stderr
    bad = run_cli("identify", robot, data, "--out", tmp_path / "x.yaml", "--hold-out", "Z")
    assert bad.returncode == 2 and "no placement or set-up 'Z'" in bad.stderr
    assert not (tmp_path / "x.yaml").exists()


# --------------------------------------------------------------------- report maps
def _images_per_page(pdf: Path) -> list[int]:
    from pypdf import PdfReader

    return [len(page.images) for page in PdfReader(str(pdf)).pages]


def test_report_maps_touches_on_mukca(files):
    """After the per-hole bars, one 3D map per placement (one panel per model): six figures
    for panda_3's six placements, on a few pages, built in about a second."""
    pdf = files["dir"] / "maps.pdf"
    calibrated = mukca("calibrated_urdf", "panda_3", "panda_calibrated.urdf")
    start = time.perf_counter()
    done = run_cli("validate", files["robot"], calibrated, files["data"], "--plate",
                   files["plate"], "--base", "panda_link0", "--tip", "ball_link",
                   "--report", pdf)
    elapsed = time.perf_counter() - start
    assert done.returncode == 0, done.stderr
    print(f"validate --report with maps: {elapsed:.3f} s whole process")
    text = page_texts(pdf)
    assert len(text) <= 6
    bars = next(k for k, t in enumerate(text) if "Consistency per hole" in t)
    maps = next(k for k, t in enumerate(text) if "Residual maps" in t)
    assert maps > bars
    images = _images_per_page(pdf)
    assert sum(images[bars:maps]) == 6  # one bar chart per placement
    assert sum(images[maps:]) == 6  # one map per placement
    assert "Not shown" not in " ".join(text[maps:])


def test_report_maps_points_and_the_cap(points, tmp_path):
    """A simulated tracker file: one map per set-up; with four models only three are mapped
    and, at 12 panels, placements beyond four are named as left out."""
    pdf = tmp_path / "p.pdf"
    done = run_cli("validate", points["nominal"], points["truth"], points["data"],
                   "--report", pdf)
    assert done.returncode == 0, done.stderr
    text = page_texts(pdf)
    assert len(text) == 2 and "Residual maps" in text[1]
    assert _images_per_page(pdf) == [0, 2]  # T1 and T2
    five, truth = tmp_path / "five.csv", tmp_path / "truth.yaml"
    done = run_cli("simulate", points["nominal"], "--points", "10", "--instruments", "5",
                   "--out", five, "--truth", truth, "--seed", "4")
    assert done.returncode == 0, done.stderr
    models = [points["nominal"], truth, truth, points["nominal"]]
    done = run_cli("validate", *models, five, "--report", pdf)
    assert done.returncode == 0, done.stderr
    text = " ".join(page_texts(pdf))
    assert "Not shown (at most 12 panels): placements T5." in text
    assert "Models 4 to 4 are not mapped" in text
    assert sum(_images_per_page(pdf)) == 4


def test_residual_maps_agree_with_the_figures(files, points):
    """The maps' residuals are the figures' own: touch distances to the hole's mean, point
    residuals after the rigid fit, in an independent computation."""
    from optcal.files.measurements import load_measurements
    from optcal.validate import residual_maps

    robot = load_robot(files["robot"])
    meas = load_measurements(files["data"], robot)
    maps = residual_maps(robot, meas)
    pos = sphere_positions(robot, meas.q)
    for name, m in maps.items():
        assert m["kind"] == "touches"
        for hole in HOLES:
            rows = np.flatnonzero((meas.placement == name) & (meas.hole == hole))
            mean = pos[rows].mean(axis=0)
            np.testing.assert_allclose(m["means"][hole], mean, atol=1e-9)
            mine = m["residual"][m["hole"] == hole]
            np.testing.assert_allclose(np.sort(mine),
                                       np.sort(np.linalg.norm(pos[rows] - mean, axis=1)),
                                       atol=1e-9)
    robot = load_robot(points["truth"])
    meas = load_measurements(points["data"], robot, hole_required=False)
    pos = sphere_positions(robot, meas.q)
    for name, m in residual_maps(robot, meas).items():
        rows = np.flatnonzero(meas.placement == name)
        fitted = _rigid_fit(meas.point[rows], pos[rows])
        np.testing.assert_allclose(m["xyz"], pos[rows], atol=1e-9)
        np.testing.assert_allclose(m["residual"], np.linalg.norm(fitted - pos[rows], axis=1),
                                   atol=1e-6)


def test_report_maps_plane_touches(tmp_path):
    """Plane touches are mapped by their distance to their face's best plane."""
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.validate import plane_distances, residual_maps

    root = Path(__file__).resolve().parents[1] / "optcal" / "data"
    nominal, plate = root / "robots" / "industrial6r.yaml", root / "plates" / "six_hole_faces.yaml"
    data, truth, pdf = tmp_path / "f.csv", tmp_path / "t.yaml", tmp_path / "f.pdf"
    done = run_cli("simulate", nominal, plate, "--face-touches", "8", "--out", data,
                   "--truth", truth, "--seed", "2", "--placements", "A")
    assert done.returncode == 0, done.stderr
    robot = load_robot(nominal)
    meas = load_measurements(data, robot, load_plate(plate))
    m = residual_maps(robot, meas)["A"]
    pos = sphere_positions(robot, meas.q)
    want = np.concatenate([np.abs(plane_distances(pos[meas.plane == p]))
                           for p in dict.fromkeys(meas.plane[meas.is_plane].tolist())])
    np.testing.assert_allclose(np.sort(m["plane_residual"]), np.sort(want), atol=1e-9)
    done = run_cli("validate", nominal, truth, data, "--plate", plate, "--report", pdf)
    assert done.returncode == 0, done.stderr
    text = page_texts(pdf)
    assert "Residual maps" in text[-1] and "plane touches (triangles)" in text[-1]
    assert _images_per_page(pdf)[-1] == 1  # placement A, two panels in one figure
    lines = data.read_text().splitlines()
    column = lines[0].split(",").index("plane")
    faces_only = tmp_path / "faces.csv"
    faces_only.write_text("\n".join([lines[0]] + [r for r in lines[1:]
                                                  if r.split(",")[column]]) + "\n")
    done = run_cli("validate", nominal, faces_only, "--plate", plate, "--report", pdf)
    assert done.returncode == 0, done.stderr
    assert _images_per_page(pdf)[-1] == 1 and "Residual maps" in page_texts(pdf)[-1]
