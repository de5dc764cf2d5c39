"""The identification report: numbers as in the result, pages that render and fit A4."""

from __future__ import annotations

import copy
import json

import pytest

from optcal.exceptions import DataError
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from optcal.reports.identify import format_param, headline_lines, mm, write_identify_report
from tests.conftest import PLATE_PATH, robot_path
from tests.pdf_tools import ink_in_side_margins, page_texts, render_pages
from tests.report_data import identify_result, seven_axis_robot


@pytest.fixture(scope="module")
def result6():
    return identify_result(load_robot(robot_path("industrial6r")), load_plate(PLATE_PATH))


@pytest.fixture(scope="module")
def result7():
    return identify_result(seven_axis_robot(), load_plate(PLATE_PATH), seed=1)


@pytest.fixture(scope="module")
def report6(result6, tmp_path_factory):
    path = tmp_path_factory.mktemp("report6") / "report.pdf"
    write_identify_report(result6, path)
    return path


def test_headline_numbers_are_in_the_pdf(result6, report6):
    texts = page_texts(report6)
    cover = texts[0]
    summary = result6["validation"]["summary"]
    for key in ("before_third", "after_third", "before_mean", "after_mean"):
        for stat in ("mean", "max"):
            assert f"{mm(summary[key][stat])} mm" in cover, (key, stat)
    truth = result6["truth"]
    for part in ("nominal", "model"):
        assert f"RMS {mm(truth[part]['rms_mm'])} mm" in cover
        assert f"max {mm(truth[part]['max_mm'])} mm" in cover
    assert f"before {mm(result6['fit']['rms_before_mm'])} mm" in cover
    assert "as the seed paper states it" in cover
    assert "industrial6r" in cover and "touches.csv" in cover and "0.1.0" in cover
    # the headline says what the numbers are: the calibration improved the figures
    assert summary["after_third"]["mean"] < summary["before_third"]["mean"]
    assert len(headline_lines(result6)) == 4  # no leave-one-out figure in this result


def test_parameter_table_holds_every_value_as_formatted(result6, report6):
    text = " ".join(page_texts(report6))
    for p in result6["parameters"]:
        assert f" {p['name']} {p['unit']} {format_param(p['nominal'], p['unit'])}" in text, \
            p["name"]
        assert format_param(p["calibrated"], p["unit"]) in text
        if p["status"] == "identified":
            assert format_param(p["correction"], p["unit"]) in text
            assert format_param(p["std"], p["unit"]) in text
    assert "fixed: absorbed by the base" in text
    assert "fixed: overall scale without a length reference" in text
    n_ident = sum(p["status"] == "identified" for p in result6["parameters"])
    assert f"{n_ident} of {len(result6['parameters'])} parameters identified" in text


def test_sections_outliers_solver_warnings(result6, report6):
    text = " ".join(page_texts(report6))
    for heading in ("Parameters", "Identifiability and observability", "Fit and per-row",
                    "Hole-distance validation", "Outliers", "Solver", "Warnings",
                    "Against the true robot"):
        assert heading in text
    (outlier,) = result6["outliers"]
    assert f"{outlier['line']} {outlier['placement']} {outlier['hole']} {outlier['touch']} " \
        f"{mm(outlier['residual_mm'])}" in text
    for k, value in result6["identifiability"]["observability"].items():
        assert k in text
        assert f"{value:.4g}" in text
    assert "Solve_Succeeded" in text
    assert result6["warnings"][0][:40] in text
    for pair in result6["validation"]["pairs"]:
        assert f"{pair['hole_a']}-{pair['hole_b']} {mm(pair['spacing_mm'])} " \
            f"{mm(pair['before_third_mm'])} {mm(pair['after_third_mm'])}" in text
    for t in result6["touches"][:10]:
        assert f"{t['line']} {t['placement']} {t['hole']} {t['touch']} " \
            f"{mm(t['residual_before_mm'])} {mm(t['residual_after_mm'])}" in text


def test_pages_render_and_stay_inside_a4(report6, tmp_path):
    from pypdf import PdfReader

    reader = PdfReader(str(report6))
    for page in reader.pages:  # A4 portrait, in points
        assert abs(float(page.mediabox.width) - 595.28) < 1.0
        assert abs(float(page.mediabox.height) - 841.89) < 1.0
    pngs = render_pages(report6, tmp_path / "png")
    assert len(pngs) == len(reader.pages) >= 5
    assert not any(ink_in_side_margins(p) for p in pngs)


def test_seven_axis_table_and_long_tables_split_cleanly(result7, tmp_path):
    assert len(result7["parameters"]) == 44
    path = tmp_path / "r7.pdf"
    write_identify_report(result7, path)
    texts = page_texts(path)
    text = " ".join(texts)
    for p in result7["parameters"]:
        assert f" {p['name']} {p['unit']} {format_param(p['nominal'], p['unit'])}" in text
    # every page that carries parameter rows starts the table with its header
    header = ("parameter unit nominal correction calibrated 1 sigma data at bound status / why "
              "fixed")
    pages = [t for t in texts if " alpha1 deg " in t or " base_yaw deg " in t]
    assert pages and all(header in t for t in pages)
    # the per-touch table (60 rows) runs over more than one page, header repeated
    touch_header = "line placement hole / point touch before (mm) after (mm) note"
    with_touch_rows = [t for t in texts if touch_header in t]
    assert len(with_touch_rows) >= 2
    last = result7["touches"][-1]
    assert f"{last['line']} {last['placement']} {last['hole']} {last['touch']} " \
        f"{mm(last['residual_before_mm'])}" in with_touch_rows[-1]
    pngs = render_pages(path, tmp_path / "png")
    assert len(pngs) == len(texts)
    assert not any(ink_in_side_margins(p) for p in pngs)


def test_result_without_truth_pairs_or_outliers(result6, tmp_path):
    result = copy.deepcopy(result6)
    result["truth"] = None
    result["outliers"] = []
    result["validation"] = {"pairs": [], "summary": {}}
    result["plate"] = None
    result["warnings"] = ["no plate: hole spacing not checked"]
    path = tmp_path / "bare.pdf"
    write_identify_report(result, path)
    text = " ".join(page_texts(path))
    assert "No hole pairs with a known spacing" in text
    assert "No outlying touches." in text
    assert "Against the true robot" not in text
    assert "no plate: hole spacing not checked" in text


def test_missing_key_is_a_data_error(result6, tmp_path):
    result = copy.deepcopy(result6)
    del result["parameters"][3]["std"]
    with pytest.raises(DataError, match=r"parameters\[3\]\.std"):
        write_identify_report(result, tmp_path / "x.pdf")
    assert not (tmp_path / "x.pdf").exists()


def test_cli_report(result6, tmp_path, cli):
    path = tmp_path / "result.json"
    path.write_text(json.dumps(result6), encoding="utf-8")
    out = tmp_path / "out" / "report.pdf"
    proc = cli("report", path, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes().startswith(b"%PDF")
    summary = result6["validation"]["summary"]
    assert f"{mm(summary['after_third']['max'])} mm" in page_texts(out)[0]


@pytest.mark.parametrize("content, needle", [
    ('{"robot": {"name": "x"},\n  "data": ', "line 2"),
    ("[1, 2]", "JSON object"),
    ('{"robot": {"name": "x"}}', "'data'"),
    ("", "empty"),
])
def test_cli_report_bad_input(tmp_path, cli, content, needle):
    path = tmp_path / "result.json"
    path.write_text(content, encoding="utf-8")
    out = tmp_path / "report.pdf"
    proc = cli("report", path, "--out", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "result.json" in lines[0] and needle in lines[0], lines
    assert not out.exists()


def test_extra_keys_of_the_identify_command(result6, tmp_path):
    """Keys that `optcal identify --json` adds beyond the agreed schema are shown too."""
    result = copy.deepcopy(result6)
    truth = result["truth"]
    result["truth"]["regions"] = {
        "workspace": {"description": "300 uniform random configurations",
                      "nominal": truth["nominal"], "model": truth["model"]},
        "plate": {"description": "300 configurations seating the probe",
                  "nominal": {"rms_mm": 1.25, "max_mm": 3.5},
                  "model": {"rms_mm": 0.0125, "max_mm": 0.03125}}}
    result["solver"]["stages"] = [{"status": "Solve_Succeeded", "iterations": 12,
                                   "time_s": 0.125, "objective": 0.0314034}]
    result["uncertainty"]["definition"] = "1 sigma of the sphere centre, sqrt(trace(J C J^T))"
    for pair in result["validation"]["pairs"]:
        pair["leave_one_out_third_mm"] = pair["after_third_mm"] * 1.5
    path = tmp_path / "extra.pdf"
    write_identify_report(result, path)
    text = " ".join(page_texts(path))
    assert "plate 1.2500 3.5000 0.0125 0.0312 300 configurations seating the probe" in text
    assert "1 Solve_Succeeded 12 0.125 0.0314034" in text
    assert "sqrt(trace(J C J^T))" in text
    pair = result["validation"]["pairs"][0]
    assert f"{mm(pair['after_mean_mm'])} {mm(pair['leave_one_out_third_mm'])}" in text


def test_parameter_table_split_over_pages_repeats_its_header(result7, tmp_path):
    """With two-line rows (every identified parameter at a bound) the 44 rows need two pages."""
    result = copy.deepcopy(result7)
    for p in result["parameters"]:
        if p["status"] == "identified":
            p["at_bound"] = True
    path = tmp_path / "split.pdf"
    write_identify_report(result, path)
    texts = page_texts(path)
    header = ("parameter unit nominal correction calibrated 1 sigma data at bound status / why "
              "fixed")
    table_pages = [k for k, t in enumerate(texts) if header in t]
    assert len(table_pages) >= 2 and table_pages == list(range(table_pages[0],
                                                                 table_pages[-1] + 1))
    for p in result["parameters"]:  # each row exactly once, on one of the table's pages
        row = f" {p['name']} {p['unit']} {format_param(p['nominal'], p['unit'])} "
        assert sum(t.count(row) for t in texts) == 1, p["name"]
    assert " alpha1 deg " in texts[table_pages[0]] and " base_yaw deg " in texts[table_pages[-1]]
    assert "YES [-20.000, 20.000]" in " ".join(texts)
    pngs = render_pages(path, tmp_path / "png")
    assert not any(ink_in_side_margins(p) for p in pngs)


def test_the_priors_spread_is_named_for_what_it_is(result6, tmp_path):
    """The prior's figure is the spread of robots it assumes, not the nominal's error."""
    result = copy.deepcopy(result6)
    result["uncertainty"]["prior_workspace_mm"] = {"mean": 25.375, "max": 35.25}
    path = tmp_path / "prior.pdf"
    write_identify_report(result, path)
    text = " ".join(page_texts(path))
    assert "prior_workspace_mm" not in text
    assert "the spread the prior assumes before any data, not this robot's measured error" in text
    assert "25.3750 35.2500" in text
