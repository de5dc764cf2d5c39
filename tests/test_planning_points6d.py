"""Point plans for a 6D instrument: the orientations join the information and the plan says
what they buy."""

from __future__ import annotations

import json
import warnings

import numpy as np

from tests.conftest import robot_path


def test_orientation_rows_join_a_point_plan_and_say_what_they_buy(industrial):
    from planning.points import information_blocks, plan_points

    kw = dict(criterion="D", candidates=60, seed=0, random_plans=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = plan_points(industrial, 2, 8, **kw)
        six = plan_points(industrial, 2, 8, orientation=True, **kw)
    assert plain.orientation is None and "with orientations" not in plain.table()
    o = six.orientation
    assert o["pred_std_mm"]["with_orientation"] < o["pred_std_mm"]["positions_only"]
    assert "with orientations (0.01 deg per axis)" in six.table()
    assert six.to_dict()["orientation"]["noise_deg"] == 0.01
    # orientations never lose a parameter, and weighting them more only adds information
    q, setup, at = six.q, six.setup, industrial.parameters()
    pick = np.arange(len(q))
    free3, _, _ = information_blocks(industrial, q, setup, at, pick, False, 0.02, 0.0)
    sharp = information_blocks(industrial, q, setup, at, pick, True, 0.02, np.radians(0.01))
    blunt = information_blocks(industrial, q, setup, at, pick, True, 0.02, np.radians(0.1))
    assert set(free3) <= set(sharp[0])
    assert list(sharp[0]) == list(blunt[0])
    w = np.random.default_rng(1).uniform(0.5, 1.0, len(q))
    M = sharp[2].information(w) - blunt[2].information(w)
    assert np.linalg.eigvalsh(M).min() > -1e-6 * np.abs(M).max()


def test_plan_cli_orientation_flag_and_6d_cover_data(industrial, tmp_path, cli):
    from tests.pose6d_data import sim6d
    from tests.test_pose6d import write_6d

    base = ["plan", robot_path("industrial6r"), "--points", "5", "--setups", "2",
            "--candidates", "30", "--random-plans", "2", "--out", tmp_path / "p.csv",
            "--json", tmp_path / "p.json"]
    done = cli(*base, "--orientation", "--orientation-noise", "0.02")
    assert done.returncode == 0, done.stderr
    assert "with orientations (0.02 deg per axis)" in done.stdout
    plan = json.loads((tmp_path / "p.json").read_text())
    assert plan["orientation"]["pred_std_mm"]["with_orientation"] > 0
    _, meas, _ = sim6d(industrial, poses=12)
    data = write_6d(industrial, meas, tmp_path / "d.csv")
    done = cli(*base, "--cover", data)  # the instrument measures orientations: on
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "p.json").read_text())["orientation"] is not None
    bad = cli(*base, "--orientation", "--orientation-noise", "0")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
