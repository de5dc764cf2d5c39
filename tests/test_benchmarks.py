"""Every benchmark exits 1 when a target is missed or cannot be judged: each script's check
path run on figures made to miss (its measurements replaced, nothing long is run)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util

import pytest

from benchmarks.harness import Targets

FOUNDATION = {"position_mm": 3e-13, "jacobian": 3e-13, "build_s": 0.06, "casadi_s": 0.07,
              "numpy_s": 6.0, "same": 5e-13, "python_s": 0.03, "optcal_s": 0.07}


@pytest.fixture
def recorded(monkeypatch):
    """The results files a run would write: (name, summary, checks), none on disk."""
    calls = []
    monkeypatch.setattr("benchmarks.results.record",
                        lambda name, summary, checks=None, command=None, table=None:
                        calls.append((name, summary, list(checks or []))))
    return calls


def bench(name: str):
    return importlib.import_module(f"benchmarks.{name}")


# --------------------------------------------------------------------- the harness
def test_targets_exit_1_on_a_miss_on_nothing_judged_and_on_what_cannot_be_judged(capsys):
    assert Targets("x").extend([("a", True), ("b", True)]).exit_code == 0
    assert Targets("x").extend([("a", True), ("b", False)]).exit_code == 1
    assert Targets("x").exit_code == 1  # a run that judged nothing
    targets = Targets("x").extend([("a", True)])
    assert not targets.needs("no_such_module_here", "the speed target", "pip install it")
    assert targets.exit_code == 1
    assert targets.needs("numpy", "a target", "pip install numpy")
    targets.report()
    out = capsys.readouterr().out
    assert "FAIL  the speed target: not judged (no_such_module_here is not installed" in out
    assert "1 of 2 targets met" in out


def test_finish_records_the_checks_and_returns_the_status(recorded):
    assert Targets("demo").extend([("a", True), ("b", False)]).finish("the summary") == 1
    assert recorded == [("demo", "the summary", [("a", True), ("b", False)])]
    assert Targets("demo").extend([("a", True)]).finish(None) == 0
    assert len(recorded) == 1  # None: no results file


# --------------------------------------------------------------------- scripts judging figures
def test_foundation(recorded, monkeypatch):
    module = bench("bench_foundation")
    assert module.judge(FOUNDATION).exit_code == 0
    for key, value in (("position_mm", 1e-6), ("numpy_s", 0.1), ("optcal_s", 0.5)):
        assert module.judge({**FOUNDATION, key: value}).exit_code == 1, key
    monkeypatch.setattr(module, "measure", lambda: {**FOUNDATION, "same": 1e-3})
    assert module.main() == 1 and recorded[-1][0] == "bench_foundation"


def test_compensate(recorded, monkeypatch):
    module = bench("compensate")
    good = ("ur5", 1000, 3e-13, 2.9, 0.65, 12.8, True, 0.03, 0.05)
    assert module.judge([good]).exit_code == 0
    for k, value in ((1, 999), (2, 1e-3), (5, 2.0), (6, False), (7, 0.5)):
        bad = good[:k] + (value,) + good[k + 1:]
        assert module.judge([good, bad]).exit_code == 1, k
    monkeypatch.setattr(module, "measure", lambda: [good[:1] + (10,) + good[2:]])
    assert module.main() == 1


def test_ident_paths(monkeypatch):
    module = bench("bench_ident_paths")
    same = {"gap_mm": 1e-7, "converged": {"nlp": True, "lm": True}}
    assert module.judge({"plate pattern": same}).exit_code == 0
    assert module.judge({"plate pattern": {**same, "gap_mm": 1e-3}}).exit_code == 1
    assert module.judge({"hole points": {**same, "converged": {"nlp": True,
                                                                "lm": False}}}).exit_code == 1
    monkeypatch.setattr(module, "measure", lambda touches, repeat: {"p": {**same,
                                                                          "gap_mm": 1.0}})
    assert module.main([]) == 1


def test_planning_bound():
    module = bench("bench_planning_bound")
    assert module.judge({"ur5": {"gap": 0.01, "plan_mm": 0.2}}).exit_code == 0
    assert module.judge({"ur5": {"gap": 0.08, "plan_mm": 0.2}}).exit_code == 1
    assert module.judge({"ur5": {"gap": 0.01, "plan_mm": 0.2,
                                 "cvxpy_bound_mm": 0.3}}).exit_code == 1


def test_identify_accuracy_and_the_main_path(recorded, monkeypatch):
    module = bench("bench_identify")
    good = {"worst_ratio": 40.0, "crb_ratio": 1.05, "spacing_worst": 0.02}
    assert Targets("x").extend(module.accuracy_checks({("ur5", "paper"): good})).met
    for key, value in (("worst_ratio", 10.0), ("crb_ratio", 1.3), ("spacing_worst", 0.06)):
        checks = module.accuracy_checks({("ur5", "paper"): {**good, key: value}})
        assert Targets("x").extend(checks).exit_code == 1, key
    monkeypatch.setattr(module, "speed_section",
                        lambda plate, quick, full_big=False: ([("60-touch identify", False)], {}))
    monkeypatch.setattr(module, "speed_sentence", lambda speed: "speed.")
    assert module.main(["--speed-only"]) == 1
    assert recorded[-1][2] == [("60-touch identify", False)]


def test_study_and_its_dask_targets_without_distributed():
    module = bench("bench_study")
    json_text = '{"plan": {"values": {"workspace_rms": [1, 2, 3]}}}'
    good = {"n": 100, "dask": 400, "compare": 2000, "w_identify": 1.0, "o_identify": 0.0,
            "w_study": 4.0, "o_study": 0.0, "w_serial": 1.5, "o_serial": 0.0,
            "w_two": 0.85, "o_two": 0.0, "j_serial": json_text, "j_two": json_text,
            "w_local_m": 4.0, "o_local_m": 0.0, "j_local_m": json_text,
            "w_compare": 100.0, "o_compare": 0.0, "bootstrap_gap": 0.03,
            "killed_same": True, "killed_at": 51, "killed_trials": 100, "killed_note": "",
            "w_dask": 4.2, "o_dask": 0.0, "j_dask": json_text}
    assert module.judge(good).exit_code == 0
    for worse in ({"w_identify": 0.2}, {"w_study": 5.5}, {"w_serial": 6.0, "w_two": 1.0},
                  {"w_two": 1.5}, {"w_compare": 400.0}, {"bootstrap_gap": 0.2},
                  {"killed_same": False}, {"w_dask": 4.5}, {"j_dask": "{}"}):
        assert module.judge({**good, **worse}).exit_code == 1, worse
    without = {k: v for k, v in good.items() if "dask" not in k or k == "dask"}
    assert module.judge(without).exit_code == 1  # not judged on this machine: a miss
    assert "Dask not installed" in module.summary(without)


def test_scale():
    module = bench("bench_scale")
    curve = [(500, 100, 0.5), (5000, 500, 0.9), (9840, 1000, 1.3)]
    assert module.judge(curve, 1e-4, True).exit_code == 0
    assert module.judge(curve[:2] + [(9840, 1000, 2.5)], 1e-4, True).exit_code == 1
    assert module.judge(curve[:2] + [(9840, 1000, 1.9)], 1e-4, True).exit_code == 1  # not linear
    assert module.judge(curve, 1e-2, True).exit_code == 1
    assert module.judge(curve, 1e-4, False).exit_code == 1


def test_tracker(recorded, monkeypatch):
    module = bench("bench_tracker")
    good = {"nominal": 2.0, "ours": 0.01, "crb": 0.009, "worst": 100.0, "fit_ms": 50.0}
    assert Targets("x").extend(module.judge({"ur5": good})).met
    assert not Targets("x").extend(module.judge({"ur5": {**good, "crb": 0.005}})).met
    assert not Targets("x").extend(module.judge({"ur5": {**good, "nominal": 0.1}})).met
    monkeypatch.setattr(module, "crb_section", lambda seeds, noise: {"ur5": {**good,
                                                                            "crb": 0.001}})
    assert module.main(["--seeds", "1", "--no-figaroh"]) == 1
    # FIGAROH asked for and not installed: its target is a miss, not a pass
    monkeypatch.setattr(module, "crb_section", lambda seeds, noise: {"ur5": good})
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "figaroh" else real(name, *a))
    assert module.main(["--seeds", "1"]) == 1
    assert "not judged" in recorded[-1][2][-1][0]


def test_figaroh_side_without_figaroh_and_on_a_miss(recorded, monkeypatch):
    module = bench("figaroh_side")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "figaroh" else real(name, *a))
    assert module.main([]) == 1 and recorded == []
    monkeypatch.setattr(importlib.util, "find_spec", real)
    monkeypatch.setattr(module, "ur10_urdf_source", lambda: None)
    missed = module.Outcome(1, [], argparse.Namespace(), 0.0, "nothing", "nothing")
    monkeypatch.setattr(module, "run", lambda argv, optcal_fit=None: missed)
    monkeypatch.setattr(module.Outcome, "summary", lambda self: "summary")
    assert module.main([]) == 1
    assert recorded[-1][2] == [(f"{module.TARGET} (its table above)", False)]


def test_mukca():
    module = bench("mukca")
    good = module.Summary(a=0.1, b=0.1, c_mean=0.1, c_worst=0.2, ratio_a=0.9, ratio_b=0.7,
                          ratio_c=1.0, ratio_b_held=0.7)
    assert module.judge({"panda_6": good}, {"panda_6": 0}).exit_code == 0
    from dataclasses import replace

    assert module.judge({"panda_6": replace(good, ratio_b=0.9)}, {"panda_6": 0}).exit_code == 1
    assert module.judge({"panda_6": good}, {"panda_6": 1}).exit_code == 1


# --------------------------------------------------------------------- scripts judging inline
def test_planning_main_path(recorded, monkeypatch):
    module = bench("bench_planning")
    monkeypatch.setattr(module, "TARGETS", Targets("bench_planning"))
    monkeypatch.setattr(module, "bench_default",
                        lambda name, candidates, seeds: module.target(name, False, "missed"))
    assert module.main(["--robots", "ur5", "--skip-cli", "--skip-placements",
                        "--workers", "1"]) == 1
    assert recorded[-1][2] == [("ur5: missed", False)]


def test_terms_main_path(recorded, monkeypatch):
    module = bench("bench_terms")

    def fits(auto_rms: float, chosen) -> dict:
        return {"geometry": {"rms": 0.1, "s": 1.0, "chosen": []},
                "forced": {"rms": 0.05, "s": 1.0, "chosen": ["harmonic"]},
                "auto": {"rms": auto_rms, "s": 1.0, "chosen": chosen}, "nominal": 1.0}

    monkeypatch.setattr(module, "run", lambda name, seed, plate: {
        "terms": fits(0.05, ["harmonic"]), "plain": fits(0.1, [])})
    assert module.main(["--seeds", "1"]) == 0
    monkeypatch.setattr(module, "run", lambda name, seed, plate: {  # terms not recovered
        "terms": fits(0.09, ["harmonic"]), "plain": fits(0.1, [])})
    assert module.main(["--seeds", "1"]) == 1


def test_capture_main_path(recorded, monkeypatch, tmp_path):
    module = bench("bench_capture")
    monkeypatch.setattr(module, "bench_speed", lambda plan, folder: {
        "checks": [("speed: 60 touches in 12 s (<= 10 s)", False)], "text": "slow."})
    assert module.main(["--only", "speed", "--plan", str(tmp_path / "plan.csv")]) == 1


def test_programs_main_path(recorded, monkeypatch):
    module = bench("bench_programs")
    monkeypatch.setattr(module, "optcal", lambda *args: 0.0)

    def refused(work, name, language, suffix, plan):
        raise module.CommandFailed("approach out of reach")

    monkeypatch.setattr(module, "round_trip", refused)
    monkeypatch.setattr(module, "reachable_approaches", lambda name, plan: "59 of 60")
    monkeypatch.setattr(module, "compensation", lambda work, path, name, calibrated: {
        "name": path.name, "seconds": 1.0, "baseline": 1.0, "targets": 3,
        "kinds": {"joint": 3, "cartesian": 0}, "joint_deg": 0.0, "pose_mm": 0.0,
        "pose_deg": 0.0, "least_moved_deg": 0.01, "identical_outside": True})
    assert module.main(["--quick"]) == 1
    name, _, checks = recorded[-1]
    assert name == "bench_programs" and [ok for _, ok in checks].count(False) == 3


def test_ipa_ur10(recorded, monkeypatch):
    module = bench("ipa_ur10")

    def entry(on_other, other, predicted=None, converged=True):
        return {"on_other": on_other, "other": other, "share": 1.0, "reasons": [],
                "predicted": predicted, "inside": on_other, "converged": converged,
                "status": "converged", "spread": None}

    good = {("B", "default"): entry(0.50, "C", 0.52), ("B", "geometry only"): entry(0.59, "C"),
            ("C", "default"): entry(0.52, "B", 0.50), ("C", "geometry only"): entry(0.90, "B")}
    assert all(ok for _, ok in module.check(good))
    for key, change in ((("B", "default"), {"on_other": 0.52, "inside": 0.52}),
                        (("C", "default"), {"predicted": 0.8}),
                        (("C", "geometry only"), {"converged": False}),
                        (("B", "default"), {"share": 0.5})):
        bad = {**good, key: {**good[key], **change}}
        assert not all(ok for _, ok in module.check(bad)), (key, change)
    monkeypatch.setattr(module, "run", lambda quick: (bad, module.check(bad)))
    assert module.main(["--quick"]) == 1
    assert recorded[-1][0] == "ipa_ur10"


def _mukca_figures(optcal_right: float = 0.27) -> dict:
    rows = {"front": {"nominal": (8.8, 6.9), "optcal": (0.18, 0.06), "authors": (0.18, 0.003)},
            "left": {"nominal": (10.6, 3.5), "optcal": (0.22, 0.13), "authors": (0.22, 0.2)},
            "right": {"nominal": (10.6, 8.2), "optcal": (optcal_right, 0.01),
                      "authors": (0.29, 0.07)}}
    rows["overall"] = rows["left"]
    return {"panda_6": {"training": "front", "placements": rows}}


def test_validate_mukca(recorded, monkeypatch):
    module = bench("validate_mukca")
    assert module.judge(_mukca_figures()).exit_code == 0
    assert module.judge(_mukca_figures(optcal_right=0.4)).exit_code == 1  # worse than theirs
    assert module.judge(_mukca_figures(optcal_right=2.0)).exit_code == 1  # near the nominal
    table = module.table(_mukca_figures())
    assert table["columns"][2:] == ["nominal", "optcal", "authors' URDF"]
    assert table["rows"][0][:2] == ["panda_6", "front (optcal's fit)"]
    monkeypatch.setattr(module, "measure", lambda: _mukca_figures(optcal_right=0.4))
    assert module.main() == 1 and recorded[-1][0] == "validate_mukca"


def test_validate_speed(recorded, monkeypatch):
    module = bench("bench_validate")
    assert module.judge({"points_s": 0.8, "touches_s": 0.5}).exit_code == 0
    for key in ("points_s", "touches_s"):
        figures = {"points_s": 0.8, "touches_s": 0.5, key: 1.2}
        assert module.judge(figures).exit_code == 1, key
    monkeypatch.setattr(module, "measure", lambda: {"points_s": float("inf"),
                                                    "touches_s": 0.5})
    assert module.main() == 1 and recorded[-1][0] == "bench_validate"


def test_results_render_a_table_under_its_item(tmp_path, monkeypatch):
    import benchmarks.results as results

    monkeypatch.setattr(results, "RESULTS", tmp_path)
    results.record("x", "the summary", [("a", True)], command="python x.py",
                   table={"columns": ["robot", "mm"], "rows": [["p", 0.25]]})
    text = results.render()
    assert text.splitlines()[0].startswith("- `python x.py` (")
    assert text.endswith("\n\n  | robot | mm |\n  | --- | --- |\n  | p | 0.25 |")


def test_ipa_ur10_6d(recorded, monkeypatch):
    module = bench("ipa_ur10_6d")

    def entry(six, three, orientation, other, converged=True):
        return {"position_6d_mm": six, "position_3d_mm": three, "orientation_6d_deg":
                orientation, "other": other, "converged": converged}

    good = {"B": entry(0.505, 0.504, 0.06, "C"), "C": entry(0.500, 0.503, 0.056, "B"),
            "conventions": [(0.083, "XYZ"), (6.0, "XYX")],
            "nominal": {"B": {"position_mm": 2.9, "orientation_deg": 0.085},
                        "C": {"position_mm": 5.7, "orientation_deg": 0.083}}}
    assert all(ok for _, ok in module.check(good))
    for key, change in (("B", {"position_6d_mm": 0.507}), ("C", {"orientation_6d_deg": 0.11}),
                        ("C", {"converged": False}),
                        ("conventions", [(0.08, "ZYX"), (0.09, "XYZ")])):
        bad = {**good, key: change if key == "conventions" else {**good[key], **change}}
        assert not all(ok for _, ok in module.check(bad)), (key, change)
    monkeypatch.setattr(module, "run", lambda quick: (bad, module.check(bad)))
    assert module.main(["--quick"]) == 1
    assert recorded[-1][0] == "ipa_ur10_6d"


def test_planes(recorded, monkeypatch):
    module = bench("bench_planes")
    gain = {"ur5": {"pred_holes": 0.14, "pred_mixed": 0.13, "sim_holes": 0.15,
                    "sim_mixed": 0.14, "sim_mixed_limit": 0.155, "seeds": 2, "faces": ["top"],
                    "face_touches": 4, "touches": 60, "face_plane_mm": 1e-8}}
    crb = {"ur5": {"identifiable": 20, "ratio": 1.0, "rms_z": 1.1, "seeds": 6}}
    bowls = {"ur5": {"runs": 4, "refused": 4, "written_worse": 0, "forced_ratio": 3.0}}
    speed = {"seconds": 1.3, "rows": 2500}
    assert Targets("x").extend(module.judge(gain, crb, bowls, speed)).met
    worse = {"ur5": {**gain["ur5"], "sim_mixed": 0.16}}
    assert not Targets("x").extend(module.judge(worse, crb, bowls, speed)).met
    for change in ({"pred_mixed": 0.15}, {"face_plane_mm": 0.01}):
        bad = {"ur5": {**gain["ur5"], **change}}
        assert not Targets("x").extend(module.judge(bad, crb, bowls, speed)).met
    assert not Targets("x").extend(module.judge(gain, {"ur5": {**crb["ur5"], "ratio": 1.2}},
                                                bowls, speed)).met
    assert not Targets("x").extend(module.judge(gain, crb, {"ur5": {**bowls["ur5"],
                                                                     "written_worse": 1}},
                                                speed)).met
    assert not Targets("x").extend(module.judge(gain, crb, bowls, {"seconds": 2.5})).met
    for section, value in (("gain_section", worse), ("crb_section", crb),
                           ("bowl_section", bowls)):
        monkeypatch.setattr(module, section, lambda seeds, value=value: value)
    monkeypatch.setattr(module, "speed_section", lambda quick: speed)
    monkeypatch.setattr(module, "fixed_section", lambda seeds: None)
    assert module.main(["--seeds", "1"]) == 1 and recorded[-1][0] == "bench_planes"


def test_mixed(recorded, monkeypatch, tmp_path):
    module = bench("bench_mixed")
    assert Targets("x").extend(module.judge(1.5, 3500, 3)).met
    assert not Targets("x").extend(module.judge(2.5, 3500, 3)).met
    assert not Targets("x").extend(module.judge(1.5, 3500, 400)).met
    frame, plate = module.mixed_frame(sigmas=True)
    assert len(frame) == 3500 and (frame["plane"] == "top").sum() == 500
    six = frame[frame["placement"].str.startswith("T")]
    assert len(six) == 1000 and six[["rx", "ry", "rz", "srx"]].notna().all().all()
    assert "rx" not in module.mixed_frame(orientations=False)[0].columns
    monkeypatch.setattr(module, "timed_runs", lambda *a: (2.5, 2.0, "done"))
    monkeypatch.setattr(module, "write_files", lambda tmp, sigmas, orientations: (
        tmp_path / "d.csv", tmp_path / "p.yaml", 3500))
    assert module.main([]) == 1 and recorded[-1][0] == "bench_mixed"
