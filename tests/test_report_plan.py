"""The plan report: touches, indices and relaxation as in the plan, pages that fit A4."""

from __future__ import annotations

import copy

import pytest

from optcal.exceptions import DataError
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from optcal.reports.common import fmt, fmt_sig
from optcal.reports.plan import joint_decimals, predicted_error_sentence, write_plan_report
from tests.conftest import PLATE_PATH, robot_path
from tests.pdf_tools import ink_in_side_margins, page_texts, render_pages
from tests.report_data import plan_result, seven_axis_robot


@pytest.fixture(scope="module")
def plate():
    return load_plate(PLATE_PATH)


@pytest.fixture(scope="module")
def plan_ur5(plate):
    return plan_result(load_robot(robot_path("ur5")), plate, seed=3)


@pytest.fixture(scope="module")
def report_ur5(plan_ur5, plate, tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "plan.pdf"
    write_plan_report(plan_ur5, plate, path)
    return path


def test_every_touch_with_its_joints_and_tilt(plan_ur5, report_ur5):
    text = " ".join(page_texts(report_ur5))
    units = plan_ur5["joint_units"]
    for name, unit in zip(plan_ur5["joint_names"], units, strict=True):
        assert f"{name} ({unit})" in text
    for t in plan_ur5["touches"]:
        row = " ".join([t["hole"], str(t["touch"])]
                       + [fmt(v, joint_decimals(u)) for v, u in zip(t["q"], units, strict=True)]
                       + [fmt(t["tilt_deg"], 2)])
        assert row in text, row
    assert "Placement A" in text and "Placement B" in text
    assert all(0.0 <= t["tilt_deg"] <= 40.0 + 1e-9 for t in plan_ur5["touches"])


def test_indices_and_relaxation_are_in_the_pdf(plan_ur5, report_ur5):
    texts = page_texts(report_ur5)
    text = " ".join(texts)
    plan, rand = plan_ur5["indices"]["plan"], plan_ur5["indices"]["random"]
    for key, value in plan.items():
        row = " ".join(fmt_sig(v, 5) for v in (value, rand["best"][key], rand["median"][key],
                                               rand["worst"][key]))
        assert row in text, key
    cover = texts[0]
    assert f"plan {fmt_sig(plan['log_det'], 5)}, median of {rand['count']} random plans " \
        f"{fmt_sig(rand['median']['log_det'], 5)}" in cover
    relax = plan_ur5["relaxation"]
    for key in ("bound", "rounded", "exchanged"):
        assert fmt_sig(relax[key], 8) in text
    assert "ur5" in cover and "six-hole plate" in cover
    # the plan (the best draw by log det) is at least as good as the random median
    assert plan["log_det"] >= rand["median"]["log_det"]


def test_pages_render_and_stay_inside_a4(report_ur5, tmp_path):
    pngs = render_pages(report_ur5, tmp_path / "png")
    assert len(pngs) == len(page_texts(report_ur5)) >= 3
    assert not any(ink_in_side_margins(p) for p in pngs)


@pytest.mark.slow
def test_seven_joints_fit_the_page(plate, tmp_path):
    plan = plan_result(seven_axis_robot(), plate, seed=0, random_count=2)
    assert len(plan["joint_names"]) == 7
    path = tmp_path / "plan7.pdf"
    write_plan_report(plan, plate, path)
    text = " ".join(page_texts(path))
    t = plan["touches"][-1]
    assert " ".join(fmt(v, 3) for v in t["q"]) in text
    pngs = render_pages(path, tmp_path / "png")
    assert not any(ink_in_side_margins(p) for p in pngs)


def test_missing_keys_are_data_errors(plan_ur5, plate, tmp_path):
    plan = copy.deepcopy(plan_ur5)
    del plan["touches"][2]["tilt_deg"]
    with pytest.raises(DataError, match=r"touches\[2\]\.tilt_deg"):
        write_plan_report(plan, plate, tmp_path / "x.pdf")
    plan = copy.deepcopy(plan_ur5)
    plan["touches"][0]["q"] = plan["touches"][0]["q"][:-1]
    with pytest.raises(DataError, match="joint values"):
        write_plan_report(plan, plate, tmp_path / "x.pdf")
    assert not (tmp_path / "x.pdf").exists()


def test_optional_parts_may_be_missing_and_prismatic_joints_in_mm(plate, tmp_path):
    plan = plan_result(load_robot(robot_path("paper-p5r")), plate, seed=3, random_count=2)
    assert plan["joint_units"][:2] == ["mm", "deg"]
    t = plan["touches"][4]
    row = " ".join(fmt(v, 3) for v in t["q"])
    del plan["relaxation"], plan["timing_s"]
    plan["indices"] = {"plan": plan["indices"]["plan"]}
    for t in plan["touches"]:
        t.pop("axis"), t.pop("sphere")
    path = tmp_path / "bare.pdf"
    write_plan_report(plan, plate, path)
    text = " ".join(page_texts(path))
    assert "Relaxation bound" not in text
    assert "j1 (mm) j2 (deg)" in text and row in text
    assert fmt_sig(plan["indices"]["plan"]["O1"], 5) in text


def test_numpy_values_in_the_plan(plan_ur5, plate, tmp_path):
    import numpy as np

    plan = copy.deepcopy(plan_ur5)
    for t in plan["touches"]:
        t["q"] = np.array(t["q"])
        t["axis"], t["sphere"] = np.array(t["axis"]), np.array(t["sphere"])
        t["tilt_deg"] = np.float64(t["tilt_deg"])
    plan["indices"]["plan"] = {k: np.float32(v) for k, v in plan["indices"]["plan"].items()}
    path = tmp_path / "np.pdf"
    write_plan_report(plan, plate, path)
    text = " ".join(page_texts(path))
    t = plan_ur5["touches"][0]
    assert " ".join(fmt(v, 3) for v in t["q"]) in text
    assert fmt_sig(np.float32(plan_ur5["indices"]["plan"]["O3"]), 5) in text


@pytest.fixture(scope="module")
def planned_placements(plate, tmp_path_factory):
    """A plan of the planner with two placements it chose in a region (few candidates)."""
    import numpy as np

    from planning.plan import make_plan
    from planning.region import box_region, parse_box

    robot = load_robot(robot_path("industrial6r"))
    region = box_region(robot, parse_box("-100:500,-300:300,0:250"), np.random.default_rng(0),
                        samples=100)
    res = make_plan(robot, plate, candidates=12, seed=5, region=region, placements=2,
                    random_plans=2, operator_plans=2)
    path = tmp_path_factory.mktemp("placements") / "plan.pdf"
    write_plan_report(res.to_dict(), res.plate, path)
    return res, path


def test_the_region_the_placements_and_the_error_map(planned_placements, tmp_path):
    res, path = planned_placements
    texts = page_texts(path)
    text = " ".join(texts)
    assert "Where the plate goes, and where the error is" in text
    for name, pl in res.plate.placements.items():
        assert f"Placement {name}" in text
        assert f"xyz [{', '.join(fmt(v, 1) for v in pl.xyz)}] mm" in text
    idx, op = res.indices, res.operator_indices["median"]
    cover = texts[0]
    assert f"Predicted error over the region: {fmt_sig(idx['pred_std_mm'], 4)} mm" in cover
    assert f"(plan / operator {fmt_sig(idx['pred_std_mm'] / op['pred_std_mm'], 3)})" in cover
    assert f"{fmt(100 * res.design.error_gap, 2)} % smaller" in cover
    assert "Placements chosen by the planner: 2 of" in cover
    err = res.error_map["std_mm"]
    assert f"largest {fmt_sig(max(err), 4)} mm" in text
    assert "operator median" in text
    pngs = render_pages(path, tmp_path / "png")
    assert not any(ink_in_side_margins(p) for p in pngs)


def test_one_predicted_error_in_the_terminal_the_json_and_the_pdf(cli, tmp_path):
    import json

    out, js, pdf = tmp_path / "plan.csv", tmp_path / "plan.json", tmp_path / "plan.pdf"
    proc = cli("plan", robot_path("industrial6r"), PLATE_PATH, "--out", out, "--json", js,
               "--report", pdf, "--candidates", "12", "--random-plans", "3")
    assert proc.returncode == 0, proc.stderr
    plan = json.loads(js.read_text())
    value = plan["indices"]["plan"]["pred_std_mm"]
    sentence = predicted_error_sentence(plan)
    assert sentence.startswith(f"Predicted error over the workspace: {fmt_sig(value, 4)} mm")
    assert sentence in proc.stdout.splitlines()
    row = next(line for line in proc.stdout.splitlines()
               if line.startswith("predicted error (mm)"))
    assert float(row.split()[3]) == pytest.approx(value, rel=1e-4)
    cover = page_texts(pdf)[0]
    assert " ".join(sentence.split()) in cover
    # no other figure is called the predicted error, on the terminal or in the PDF
    text = proc.stdout + " ".join(page_texts(pdf))
    assert text.count("Predicted error over") == 2
    # the report of a plan of 60 touches, its imports included, takes under 2 s of CPU
    # (CPU time: what the report costs, whatever else the machine runs)
    assert plan["timing_s"]["report_cpu"] < 2.0, plan["timing_s"]
