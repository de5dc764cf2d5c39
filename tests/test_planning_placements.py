"""planning.placements: candidate placements in the region, the joint choice of N placements
and their touches, the plate file written with them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optcal.exceptions import PlanningError
from optcal.files.plate import load_plate
from planning.bounds import Sites
from planning.criteria import Criterion, criterion_value
from planning.placements import (
    BASE_CLEARANCE_MM,
    candidate_placements,
    clear_of_base,
    design_sites,
)
from planning.region import box_region, parse_box
from tests.conftest import PLATE_PATH, robot_path
from tests.test_planning_bounds import _pool

BOX = "-100:500,-300:300,0:250"

def in_box(box: np.ndarray, xyz: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """True (N,) where the points (N, 3) lie in the box (3, 2) shrunk by ``margin`` mm."""
    return np.all((xyz >= box[:, 0] + margin) & (xyz <= box[:, 1] - margin), axis=1)



def test_candidate_placements_lie_flat_in_the_box_clear_of_the_base(plate):
    box = parse_box(BOX)
    grid = candidate_placements(plate, box, np.zeros(2))
    assert len(grid) >= 10
    seated = plate.seated_points_plate()
    for pl in grid.values():
        assert pl.rpy[0] == 0.0 and pl.rpy[1] == 0.0  # flat, facing up
        T = pl.T_world_plate()
        world = seated @ T[:3, :3].T + T[:3, 3]
        assert np.all(world >= box[:, 0] - 1e-9) and np.all(world <= box[:, 1] + 1e-9)
        assert clear_of_base(plate, pl, np.zeros(2))
    everywhere = candidate_placements(plate, box)
    assert len(everywhere) > len(grid)  # some grid points sit where the robot stands
    assert BASE_CLEARANCE_MM > 0
    assert {round(math.degrees(p.rpy[2])) for p in grid.values()} == {0, 90}
    with pytest.raises(PlanningError, match="does not fit"):
        candidate_placements(plate, parse_box("0:50,0:50,0:10"))


def test_design_sites_is_within_its_bound_and_beats_random_choices(rng):
    blocks, hole, sites = _pool(rng, sites=5, holes=2, per=6)
    gram = np.eye(5)
    res = design_sites(blocks, hole, sites, 3, Criterion.I, gram, np.zeros((len(hole), 3)))
    assert len(res.sites) == 2 and len(res.selection) == 2 * 2 * 3
    assert set(sites.site[res.selection]) == set(res.sites.tolist())
    x = np.zeros(len(hole))
    x[res.selection] = 1.0
    assert criterion_value(blocks.information(x), Criterion.I, gram) == \
        pytest.approx(res.value)
    assert res.bound <= res.value * (1 + 1e-9)
    randoms = []
    for _ in range(20):
        chosen = rng.choice(5, 2, replace=False)
        sel = [rng.choice(np.flatnonzero(hole == h), 3, replace=False)
               for h in np.unique(hole) if sites.site[hole == h][0] in chosen]
        y = np.zeros(len(hole))
        y[np.concatenate(sel)] = 1.0
        randoms.append(criterion_value(blocks.information(y), Criterion.I, gram))
    assert res.value <= min(randoms) + 1e-9
    assert Sites(sites.site, 2).n_sites == 5


@pytest.fixture(scope="module")
def two_placements():
    from optcal.model.robot import load_robot
    from planning.plan import make_plan

    robot = load_robot(robot_path("industrial6r"))
    region = box_region(robot, parse_box(BOX), np.random.default_rng(0), samples=120)
    return make_plan(robot, load_plate(PLATE_PATH), candidates=15, seed=2, region=region,
                     placements=2, random_plans=2, operator_plans=2), region


def test_the_planner_chooses_placements_in_the_region(two_placements):
    res, region = two_placements
    assert list(res.plate.placements) == ["P1", "P2"]
    for name in res.plate.placements:
        assert np.all(in_box(region.box, res.plate.seated_points_world(name),
                             margin=-1e-6))
    assert set(res.candidates.placement[res.selection]) == {"P1", "P2"}
    d = res.placement_design
    assert d["count"] == 2 and d["admissible"] >= 2 and d["candidates"] >= d["admissible"]
    assert 0.0 <= d["error_gap"] < 0.2 and d["bound"] <= d["value"] * (1 + 1e-9)
    assert set(d["chosen"]) == {"P1", "P2"}
    assert all(d["candidate_placements"][c]["admissible"] for c in d["chosen"].values())
    # the two placements beat the same touches' information at either one alone
    assert res.indices["pred_std_mm"] < res.operator_indices["median"]["pred_std_mm"]


def test_placements_need_a_region(industrial, plate):
    from planning.plan import make_plan

    with pytest.raises(PlanningError, match="region"):
        make_plan(industrial, plate, candidates=10, placements=2)


def test_cli_writes_the_plate_file_the_plan_refers_to(cli, tmp_path):
    out, plate_out = tmp_path / "plan.csv", tmp_path / "plates.yaml"
    proc = cli("plan", robot_path("industrial6r"), PLATE_PATH, "--out", out,
               f"--region={BOX}", "--placements", "2", "--plate-out", plate_out,
               "--candidates", "12", "--random-plans", "2")
    assert proc.returncode == 0, proc.stderr
    assert "placements chosen: P1" in proc.stdout
    plates = load_plate(plate_out)
    assert list(plates.placements) == ["P1", "P2"]
    assert plates.holes == load_plate(PLATE_PATH).holes
    data, truth = tmp_path / "data.csv", tmp_path / "true.yaml"
    proc = cli("simulate", robot_path("industrial6r"), plate_out, "--out", data, "--truth",
               truth, "--plan", out)
    assert proc.returncode == 0, proc.stderr
    assert len(data.read_text().splitlines()) == 1 + 2 * 6 * 5
    for args in (["--placements", "2", "--plate-out", tmp_path / "x.yaml"],  # no region
                 ["--placements", "2", f"--region={BOX}"],  # no plate file to write
                 ["--plate-out", tmp_path / "x.yaml"]):
        proc = cli("plan", robot_path("industrial6r"), PLATE_PATH, "--out",
                   tmp_path / "bad.csv", *args)
        assert proc.returncode != 0 and len(proc.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "bad.csv").exists() and not (tmp_path / "x.yaml").exists()
