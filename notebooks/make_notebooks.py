"""Write the notebooks of this folder (without outputs) from the cells below.

Run from the repository root: ``python notebooks/make_notebooks.py``. The test suite executes
every notebook (tests/test_notebooks.py), so edit the cells here and regenerate.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

# Every notebook starts with this: run from the repository (its root or notebooks/) without
# installing, or anywhere with optcal installed.
PATH_CELL = '''\
import sys
from pathlib import Path

for root in (Path.cwd(), Path.cwd().parent):  # the repository, when run from it
    if (root / "optcal" / "__init__.py").is_file():
        sys.path.insert(0, str(root))
        break'''

IMPORTS_CELL = '''\
import warnings
from importlib import resources
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import optcal

DATA = Path(str(resources.files("optcal") / "data"))
print("optcal", optcal.__version__, "from", Path(optcal.__file__).parent)'''

QUICKSTART = [
    new_markdown_cell("""\
# optcal quick start: plan, simulate, identify, report

The multi-hole method calibrates a serial robot with a plate of precise holes and a
ball-tipped probe: the probe is seated in every hole several times with different stylus
orientations, the joint readings are recorded, and the calibration finds the kinematic
parameter errors that make all touches of a hole put the sphere centre at one point.

This notebook runs the whole workflow from Python on the bundled UR5 and six-hole plate.
A simulated "true" robot stands in for the real one, so that the result can be checked
against the truth. The command line does the same in the same steps (`optcal plan`,
`optcal simulate`, `optcal identify`, `optcal report`)."""),
    new_code_cell(PATH_CELL),
    new_code_cell(IMPORTS_CELL),
    new_markdown_cell("""\
## 1. The robot and the plate

A robot file holds modified DH (Craig) rows with Hayati's beta; a plate file the hole
centres (plate frame, mm), the probe and where the plate is placed in the robot's world."""),
    new_code_cell('''\
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot

robot = load_robot(DATA / "robots" / "ur5.yaml")
plate = load_plate(DATA / "plates" / "six_hole.yaml")
print(robot.name, [j.name for j in robot.joints], "tool", robot.tool_xyz, "mm")
print(plate.name, "holes", list(plate.holes), "placements", list(plate.placements))'''),
    new_markdown_cell("""\
## 2. Plan the touches

For every placement and hole, `make_plan` samples feasible stylus orientations (inverse
kinematics on the nominal robot, joint limits, no collision with the plate), and chooses the
5 per hole that make the identification best conditioned (D-optimal, with each hole's unknown
point eliminated). The table compares the plan's observability indices and predicted 1-sigma
position error with random feasible plans. (`candidates=60` keeps this quick; the command
line uses 200.)"""),
    new_code_cell('''\
from planning.plan import make_plan

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    plan = make_plan(robot, plate, touches=5, candidates=60, seed=0, random_plans=10)
print(plan.table())
plan.frame().head(6)'''),
    new_markdown_cell("""\
## 3. Simulate the touches

`perturb_robot` draws a true robot (the nominal plus Gaussian parameter errors of the
`industrial` preset: 0.5 mm, 0.1 deg); `simulate_touches` seats its probe at the planned
orientations, with 0.01 mm seating noise and 0.002 deg joint-reading noise. The readings are
written as a measurement file, exactly what an operator would record, and read back."""),
    new_code_cell('''\
import tempfile

from optcal.files.measurements import load_measurements, measurements_frame, write_table
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches

work = Path(tempfile.mkdtemp(prefix="optcal-quickstart-"))
rng = np.random.default_rng(1)
truth = perturb_robot(robot, rng, ErrorPreset.INDUSTRIAL)
exp = simulate_touches(truth, plate, rng, plan=plan.plan_dict(), nominal=robot)
write_table(measurements_frame(robot, exp.placement, exp.hole, exp.touch, exp.q_recorded),
            work / "data.csv")
meas = load_measurements(work / "data.csv", robot, plate)
print(len(meas.q), "touches written to", work / "data.csv")'''),
    new_markdown_cell("""\
## 4. Identify

`identify` finds the minimal identifiable parameter set, then solves the bounded, robust
least-squares problem with IPOPT. With the plate, the known hole pattern is used (one unknown
pose per placement), which also fixes the overall scale. `truth=` adds the error against the
true robot after the best rigid alignment (a calibration cannot see where the base is)."""),
    new_code_cell('''\
from optcal.identify import identify

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    result = identify(robot, meas, plate, truth=truth)
print(result.table())'''),
    new_markdown_cell("""\
## 5. The hole-spacing check and the report

The seed paper's figure: the distance between adjacent holes' sphere centres (from each
hole's 3rd touch) against the known spacing, before and after calibration. The same
numbers, the parameter table and every other figure go into the PDF report."""),
    new_code_cell('''\
from optcal.reports.identify import write_identify_report

doc = result.to_dict()
pairs = doc["validation"]["pairs"]
labels = [f"{p['placement']}:{p['hole_a']}-{p['hole_b']}" for p in pairs]
x = np.arange(len(pairs))
fig, ax = plt.subplots(figsize=(8, 3))
ax.bar(x - 0.2, [p["before_third_mm"] for p in pairs], 0.4, label="nominal")
ax.bar(x + 0.2, [p["after_third_mm"] for p in pairs], 0.4, label="calibrated")
ax.set_xticks(x, labels, rotation=45)
ax.set_yscale("log")
ax.set_ylabel("|distance - spacing| (mm)")
ax.legend(ncol=2, loc="lower center", bbox_to_anchor=(0.5, 1.0))
plt.tight_layout()
plt.show()
summary = doc["validation"]["summary"]
print(f"hole-spacing error: mean {summary['before_third']['mean']:.4f} -> "
      f"{summary['after_third']['mean']:.4f} mm")
print(f"vs truth (plate region): RMS {doc['truth']['nominal']['rms_mm']:.4f} -> "
      f"{doc['truth']['model']['rms_mm']:.4f} mm")
write_identify_report(doc, work / "identify_report.pdf")
print("report:", work / "identify_report.pdf")'''),
    new_markdown_cell("""\
## 6. Use the calibrated model

`result.robot` is the calibrated robot (write it with `optcal.model.robot.save_robot`, same
schema as the nominal file). `compensate` turns joint targets computed on the nominal model
into commands that put the calibrated model's sphere centre where the nominal one would be."""),
    new_code_cell('''\
from optcal.compensate import base_frame_parameters, compensate
from optcal.model.kinematics import model_for

q_target = plan.q[:6]
comp = compensate(result.robot, robot, q_target)
print(comp)
nominal_point = model_for(robot).position(q_target, base_frame_parameters(robot))
calibrated_point = model_for(result.robot).position(comp.q, base_frame_parameters(result.robot))
print("max |p_cal(q_cmd) - p_nom(q_target)| =",
      f"{np.abs(calibrated_point - nominal_point).max():.2e} mm")'''),
]

SEED_PAPER = [
    new_markdown_cell("""\
# The seed paper's experiment, in simulation

The seed paper calibrated a robot with a prismatic lift and five revolute joints with a
plate of 6 holes, touching each hole 5 times in one placement of the plate. Its method: all
touches of a hole are one point, so the differences of consecutive touches (1,2), (2,3),
(3,4), (4,5) must vanish; one linearised least-squares step at the nominal parameters gives
the correction. It reports the hole-distance error (adjacent holes' centres from the 3rd
touch against the known spacing) going from 5.47 mm to 1.58 mm.

Here the same experiment is simulated on the bundled `paper-p5r` robot (a robot like theirs),
with errors of the contract's `paper` preset (3 mm, 1.5 deg), and their method
(`optcal.identify.paper_method`) is compared with ours (`optcal.identify`) on the same touches."""),
    new_code_cell(PATH_CELL),
    new_code_cell(IMPORTS_CELL),
    new_markdown_cell("""\
## Their data: Table 1

The paper prints its joint readings as a table in which a blank hole cell repeats the hole
above. optcal reads that layout directly; the bundled file is the table as printed."""),
    new_code_cell('''\
import pandas as pd

from optcal.files.measurements import load_measurements
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot

nominal = load_robot(DATA / "robots" / "paper-p5r.yaml")
plate = load_plate(DATA / "plates" / "six_hole.yaml")
table1 = DATA / "examples" / "seed_table1.csv"
print(table1.read_text().splitlines()[:4])
seed = load_measurements(table1, nominal)
print(f"{len(seed.q)} touches;", [(h, len(rows)) for _, h, rows in seed.groups()])
pd.read_csv(table1, dtype=str, keep_default_na=False).head(7)  # as printed'''),
    new_markdown_cell("""\
Their robot's nominal geometry is not published with the table, so the table's readings
cannot be calibrated here. The simulation below reproduces the experiment instead: a true
robot with errors like theirs, 6 holes x 5 touches in one placement (A), random stylus
orientations within the 40 deg tilt cone, 0.01 mm seating and 0.002 deg reading noise."""),
    new_code_cell('''\
from optcal.files.measurements import measurements_frame, parse_measurements
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches

rng = np.random.default_rng(0)
truth = perturb_robot(nominal, rng, ErrorPreset.PAPER)
exp = simulate_touches(truth, plate, rng, touches=5, placements=["A"])
frame = measurements_frame(nominal, exp.placement, exp.hole, exp.touch, exp.q_recorded)
meas = parse_measurements(frame.to_csv(index=False), nominal, plate=plate)
print(len(meas.q), "touches,", len({h for _, h, _ in meas.groups()}), "holes")'''),
    new_markdown_cell("""\
## Their method and ours

- **paper**: one linear least-squares step on the consecutive-touch differences
  (`identify_paper`), as published;
- **ours, no plate**: the bounded robust NLP on the touches only (one unknown point per hole;
  the prismatic lift moving within a hole's touches gives the length scale);
- **ours, plate pattern**: the same NLP with the known hole pattern (one unknown plate pose)."""),
    new_code_cell('''\
from optcal.identify import identify
from optcal.identify.paper_method import identify_paper

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    paper = identify_paper(nominal, meas)
    ours_points = identify(nominal, meas, None, validation=False)
    ours_plate = identify(nominal, meas, plate, validation=False)
print(paper.table().splitlines()[0])
print("paper: lengths / true lengths =", f"{paper.length_scale(truth):.4f}")
for label, res in (("ours, no plate", ours_points), ("ours, plate pattern", ours_plate)):
    fit = res.to_dict()["fit"]
    print(f"{label}: {res.status}, touch scatter RMS {fit['rms_before_mm']:.3f} -> "
          f"{fit['rms_after_mm']:.4f} mm")'''),
    new_markdown_cell("""\
## Hole-distance error before and after (the paper's figure), and the truth

The hole-distance error is the paper's own check. Since this is a simulation, we can also
measure the error against the true robot after the best rigid alignment, over configurations
that seat the probe in the plate's holes (placement A)."""),
    new_code_cell('''\
from optcal.alignment import plate_configurations, region_errors
from optcal.hole_spacing import spacing_figures

q_region = plate_configurations(truth, plate, 120, np.random.default_rng(5), placements=["A"])
models = {"nominal": nominal, "paper (their method)": paper.robot,
          "ours, no plate": ours_points.robot, "ours, plate pattern": ours_plate.robot}
rows = []
for label, model in models.items():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spacing = spacing_figures(model, meas, plate)
    vs_truth = region_errors("plate", "", q_region, nominal, truth, model)
    rows.append({"model": label, "spacing mean (mm)": spacing.third.mean,
                 "spacing max (mm)": spacing.third.max,
                 "vs truth RMS (mm)": vs_truth.model_rms_mm,
                 "vs truth max (mm)": vs_truth.model_max_mm})
figures = pd.DataFrame(rows).set_index("model")
figures.round(4)'''),
    new_code_cell('''\
pairs = {label: spacing_figures(model, meas, plate).pairs for label, model in models.items()}
names = [f"{p.hole_a}-{p.hole_b}" for p in pairs["nominal"]]
x = np.arange(len(names))
fig, ax = plt.subplots(figsize=(8, 3.2))
for k, (label, ps) in enumerate(pairs.items()):
    ax.bar(x + (k - 1.5) * 0.2, [p.third_mm for p in ps], 0.2, label=label)
ax.set_xticks(x, [f"holes {n}" for n in names])
ax.set_yscale("log")
ax.set_ylabel("|distance - spacing| (mm)")
ax.set_title("hole-distance error per adjacent pair (3rd touches), placement A")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()'''),
    new_markdown_cell("""\
With errors as large as the paper's, the nominal model's hole-distance error is many
millimetres (theirs: 5.47 mm). Their single linear step brings it down by an order of
magnitude and stops there (theirs: 1.58 mm): the step is linearised at the nominal, and
errors of millimetres and degrees are not small. (On this robot the prismatic lift moves
between touches, so their step keeps the robot's size; on an all-revolute robot it would
also shrink it, see `optcal.identify.paper_method`.) Solving the full nonlinear problem to
convergence, with bounds and a robust loss, reaches the noise floor: a few hundredths of a
millimetre, on the hole distances and against the truth alike, with or without the known
hole pattern."""),
]

PLANNING = [
    new_markdown_cell("""\
# Planned orientations vs random ones

Which five stylus orientations per hole? `make_plan` chooses them from feasible candidates
to maximise the information about the identifiable parameters (D-optimal: log det of the
Fisher information with each hole's point eliminated), and reports observability indices:
O1 (Borm and Menq), O2 (inverse condition number), O3 (smallest singular value), O4, O5,
and the predicted 1-sigma position error over the workspace and the plate region.

Here the optimised plan is compared with random feasible plans drawn from the same
candidates (uniform stylus directions in the tilt cone, uniform spin), first by the
indices, then by simulated calibrations. Robot: the bundled UR5."""),
    new_code_cell(PATH_CELL),
    new_code_cell(IMPORTS_CELL),
    new_code_cell('''\
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from planning.plan import make_plan

robot = load_robot(DATA / "robots" / "ur5.yaml")
plate = load_plate(DATA / "plates" / "six_hole.yaml")
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    plan = make_plan(robot, plate, touches=5, candidates=60, seed=0, random_plans=30)
print(plan.table())'''),
    new_markdown_cell("""\
## The indices

Larger is better for O1 to O5 and log det, smaller for the predicted errors. The bars show
the optimised plan against the median of 30 random plans and the best and worst of them
(ranked by the predicted workspace error)."""),
    new_code_cell('''\
keys = ["O1", "O2", "O3", "O5", "pred_std_mm", "plate_pattern_plate_mm"]
rand = plan.random_indices
bars = {"plan": plan.indices, "random: best": rand["best"], "random: median": rand["median"],
        "random: worst": rand["worst"]}
colours = ["tab:green", "0.45", "0.65", "0.85"]
fig, axes = plt.subplots(1, len(keys), figsize=(12, 2.8))
for ax, key in zip(axes, keys, strict=True):
    ax.bar(range(len(bars)), [v[key] for v in bars.values()], color=colours)
    ax.set_xticks(range(len(bars)), ["plan", "best", "median", "worst"], fontsize=7,
                  rotation=45)
    ax.set_title(key, fontsize=9)
fig.suptitle("plan vs random plans (best and worst by the predicted workspace error)",
             fontsize=9)
plt.tight_layout()
plt.show()'''),
    new_markdown_cell("""\
## Closing the loop: simulated calibrations

`optcal.study` (what `optcal study` runs) draws true robots (industrial preset), simulates
the touches at the planned orientations and at those of random plans of the same size,
identifies each data set with the plate pattern and scores the calibrated model against
the truth over random configurations within the joint limits (the whole workspace) and
around the plate, after the best rigid alignment. Trial k uses the same true robot for both
plans; `make_engine(workers)` runs the trials on local processes (or a Dask cluster) with the
same numbers."""),
    new_code_cell('''\
from optcal.study import Arm, PlannedTouches, make_engine, make_spec, run_study
from planning.study import random_plans

arms = [Arm("plan", "optimised plan", PlannedTouches(plan.plan_dict())),
        Arm("against", "random plans", random_plans(robot, plate, plan.plan_dict(), seed=0))]
study = run_study(make_spec(robot, plate, arms, seed=0), trials=4, engine=make_engine(1))
print(study.table())
errors = {"plan": study.values(0, "workspace_rms"), "random": study.values(1, "workspace_rms")}
achieved = np.median(errors["plan"]) / np.median(errors["random"])
predicted = plan.indices["pred_std_mm"] / rand["median"]["pred_std_mm"]
print(f"ratio plan / random (medians): {achieved:.2f} (predicted {predicted:.2f})")'''),
    new_code_cell('''\
fig, ax = plt.subplots(figsize=(5, 3))
ax.boxplot([errors["plan"], errors["random"]])
ax.set_xticks([1, 2], ["optimised plan", "random plans"])
ax.set_ylabel("workspace RMS error (mm)")
plt.tight_layout()
plt.show()'''),
    new_markdown_cell("""\
The plan's advantage is in the parameters that random orientations observe poorly; the
prediction (from the information matrix) and the simulated calibrations should agree on the
ratio within the scatter of a few seeds. `benchmarks/` holds the full comparison over more
seeds and robots."""),
]

NOTEBOOKS = {"01_quickstart.ipynb": QUICKSTART, "02_seed_paper.ipynb": SEED_PAPER,
             "03_planning_vs_random.ipynb": PLANNING}


def main() -> None:
    for name, cells in NOTEBOOKS.items():
        nb = new_notebook(cells=cells, metadata={
            "kernelspec": {"name": "python3", "display_name": "Python 3",
                           "language": "python"},
            "language_info": {"name": "python"}})
        nbformat.validate(nb)
        nbformat.write(nb, HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()
