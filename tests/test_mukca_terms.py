"""Joint terms on the shared real Pandas (MUKCa): the inertials carried by ``optcal
import-urdf --inertials``, and the default (``--terms auto``) on held-out placements.

panda_3 (six placements) is the robot the terms were studied and tuned on
(benchmarks/research); panda_6 (three placements) was held out: the default must not cost
it anything against the geometry only, and every choice shows its candidates.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from optcal.files.measurements import parse_measurements
from optcal.files.sockets import import_sockets
from optcal.identify import identify
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from tests.conftest import run_cli
from tests.test_sockets import mukca

AUTO = {"terms": ("harmonic", "compliance"), "choose_terms": True}


def inertials_urdf() -> Path:
    """example-robot-data's Panda (link inertials; in the test extra)."""
    for f in metadata.files("example-robot-data") or []:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            return Path(f.locate())
    pytest.fail("example-robot-data's panda.urdf not found (pip install '.[test]')")


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda") / "panda.yaml"
    done = run_cli("import-urdf", mukca("urdf", "panda.urdf"), "--base", "panda_link0",
                   "--tip", "ball_link", "--out", out, "--inertials", inertials_urdf())
    assert done.returncode == 0, done.stderr
    assert "gravity torques agree with Pinocchio" in done.stdout
    robot = load_robot(out)
    assert robot.has_inertials and sum(j.mass for j in robot.joints) > 15.0
    return robot


def _data(robot, name):
    imported = import_sockets(mukca("data", name), robot, spacing=50.0)
    text = imported.table.to_csv(index=False, lineterminator="\n")
    return parse_measurements(text, robot, f"{name}.csv", imported.plate), imported.plate


def _consistency(robot, meas, placement) -> float:
    """The authors' figure: mean distance of a socket's ball centres from their mean."""
    spread = []
    for pl, _, rows in meas.groups():
        if pl == placement:
            pts = sphere_positions(robot, meas.q[rows])
            spread.append(np.linalg.norm(pts - pts.mean(axis=0), axis=1))
    return float(np.concatenate(spread).mean())


def _all_but_one(robot, meas, plate, **options) -> tuple[float, list]:
    scores, chosen = [], []
    for held in meas.placements():
        train = meas.subset(np.flatnonzero(meas.placement != held))
        result = identify(robot, train, plate, **options)
        scores.append(_consistency(result.robot, meas, held))
        chosen.append(((result.fit.get("choices") or {}).get("terms") or {}).get("chosen"))
    return float(np.mean(scores)), chosen


def test_terms_pay_on_held_out_placements_of_panda_3(panda):
    meas, plate = _data(panda, "panda_3")
    geometry, _ = _all_but_one(panda, meas, plate, terms=())
    auto, chosen = _all_but_one(panda, meas, plate, **AUTO)
    assert all(c != "geometry only" for c in chosen), chosen  # the terms are kept
    assert auto < 0.88 * geometry, (auto, geometry)


def test_panda_6_held_out_costs_nothing_and_every_choice_says_why(panda):
    meas, plate = _data(panda, "panda_6")
    geometry, _ = _all_but_one(panda, meas, plate, terms=())
    auto, chosen = _all_but_one(panda, meas, plate)  # the default flags
    assert auto <= 1.02 * geometry, (auto, geometry, chosen)
    train = meas.subset(np.flatnonzero(meas.placement != "front"))
    result = identify(panda, train, plate)
    choice = result.fit["choices"]["terms"]
    assert choice["reason"] and "choice of terms:" in result.table()
