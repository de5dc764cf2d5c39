"""Plane data validated by whole surfaces held out: bowl-shaped faces (0.26-0.42 mm RMS
about their best plane) are not absorbed into a written model; flat faces are kept."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from optcal.alignment import evaluate_models
from optcal.files.plate import Face
from optcal.identify import identify
from tests.plane_data import experiment, face_plate, measurements

TWO_FACES = {"top": Face("top", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
             "side": Face("side", (0.0, -20.0, -10.0), (0.0, -1.0, 0.0))}


def _fit(bowl_mm, mode, seed=1, **options):
    from optcal.model.robot import load_robot
    from optcal.simulate import perturb_robot, simulate_face_touches, simulate_touches
    from tests.conftest import robot_path

    nominal = load_robot(robot_path("ur5"))
    plate = replace(face_plate(), faces=TWO_FACES)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, scale=0.2)  # a good nominal, as real arms have
    he = simulate_touches(truth, plate, rng, touches=4)
    fe = simulate_face_touches(truth, plate, rng, touches=16, bowl_mm=bowl_mm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if mode == "planes":
            meas, used_plate = measurements(nominal, None, fe), None
        else:
            meas, used_plate = measurements(nominal, he, fe, plate), plate
        result = identify(nominal, meas, used_plate, terms=(), **options)
    ev = evaluate_models(nominal, truth, result.robot, plate,
                         rng=np.random.default_rng(0)).to_dict()["workspace"]
    return result, ev["nominal"]["rms_mm"], ev["model"]["rms_mm"]


@pytest.mark.parametrize("bowl_mm", [0.26, 0.42])
def test_planes_alone_on_a_bowl_write_no_model_worse_than_nominal(bowl_mm):
    result, nominal_mm, model_mm = _fit(bowl_mm, "planes")
    planes = result.fit["choices"]["planes"]
    assert planes["refused"] and not planes["kept"]
    assert not result.writable and "plane touches alone" in result.refusal
    forced, _, forced_mm = _fit(bowl_mm, "planes", choose_planes=False)  # --force
    assert "planes" not in forced.fit.get("choices", {}) and forced_mm > nominal_mm


def test_planes_alone_on_flat_faces_are_kept():
    result, nominal_mm, model_mm = _fit(0.0, "planes")
    assert result.fit["choices"]["planes"]["kept"] and result.writable
    assert model_mm < nominal_mm


@pytest.mark.parametrize("bowl_mm", [0.26, 0.42])
def test_with_holes_a_bowl_is_left_out_of_the_fit(bowl_mm):
    result, nominal_mm, model_mm = _fit(bowl_mm, "plate")
    planes = result.fit["choices"]["planes"]
    assert not planes["kept"] and planes["dropped_rows"] > 0 and not planes["flat"]
    assert result.writable and model_mm < nominal_mm
    assert result.data["points"] == 0 and any("plane touches left out" in w
                                              for w in result.warnings)


def test_surfaces_are_the_held_out_units():
    from optcal.identify.crossval import surfaces

    nominal, plate, _, he, fe = experiment()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = identify(nominal, measurements(nominal, he, fe), None, terms=(),
                          validation=False, choose_planes=False)
    figure = surfaces(*result.fit_state)
    assert [s["surface"] for s in figure["surfaces"]] == ["A/top", "B/top"]
    assert all(s["rows"] == 12 for s in figure["surfaces"])
    assert figure["baseline"] == "the fit without plane touches"


def test_identify_refuses_planes_alone_on_a_bowl_and_force_writes(tmp_path, capsys):
    from optcal.cli import main
    from optcal.files.measurements import measurements_frame
    from optcal.model.robot import load_robot
    from optcal.simulate import perturb_robot, simulate_face_touches
    from tests.conftest import robot_path

    nominal = load_robot(robot_path("ur5"))
    rng = np.random.default_rng(1)
    truth = perturb_robot(nominal, rng, scale=0.2)
    fe = simulate_face_touches(truth, replace(face_plate(), faces=TWO_FACES), rng,
                               touches=16, bowl_mm=0.42)
    data, out = tmp_path / "planes.csv", tmp_path / "cal.yaml"
    measurements_frame(nominal, fe.placement, [""] * len(fe.plane), fe.touch, fe.q_recorded,
                       plane=fe.plane).to_csv(data, index=False)
    args = ["identify", str(robot_path("ur5")), str(data), "--out", str(out), "--terms", "none"]
    assert main(args) != 0 and not out.exists()
    assert "plane touches alone" in capsys.readouterr().err
    assert main(args + ["--force"]) == 0 and out.exists()


def _few_touches(seed, bowl_mm, scale):
    """Holes (3 touches each) and the top face (8 per placement) of the plate, identified
    with --plate, and with --force."""
    from optcal.model.robot import load_robot
    from optcal.simulate import perturb_robot, simulate_face_touches, simulate_touches
    from tests.conftest import robot_path

    nominal = load_robot(robot_path("ur5"))
    plate = face_plate()
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, scale=scale)
    he = simulate_touches(truth, plate, rng, touches=3)
    fe = simulate_face_touches(truth, plate, rng, touches=8, bowl_mm=bowl_mm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(nominal, measurements(nominal, he, fe, plate), plate, terms=())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_with_holes_flat_faces_touched_a_few_times_are_kept(seed):
    # two surfaces predict each other no better than the holes do: that is no reason to
    # drop touches that fit flat
    planes = _few_touches(seed, 0.0, 1.0).fit["choices"]["planes"]
    assert planes["kept"] and planes["flat"] and planes["dropped_rows"] == 0
    assert planes["surfaces_se_mm2"] is None  # two surfaces: not judged


def test_with_holes_a_bowl_whose_rim_the_loss_flags_is_left_out():
    result = _few_touches(2, 0.26, 0.2)
    planes = result.fit["choices"]["planes"]
    assert not planes["kept"] and not planes["flat"] and planes["dropped_rows"] == 16


def test_surfaces_worse_needs_a_clear_loss_over_enough_surfaces():
    from optcal.identify.choices import surfaces_worse

    def figure(pairs):
        return {"surfaces": [{"held_out_rms_mm": h, "without_planes_rms_mm": b}
                             for h, b in pairs]}

    assert surfaces_worse(figure([(0.2, 0.1), (0.3, 0.1)])) == (False, None)
    assert surfaces_worse(figure([(0.2, 0.1), (0.21, 0.1), (0.19, 0.1)]))[0]
    assert not surfaces_worse(figure([(0.2, 0.1), (0.05, 0.1), (0.12, 0.1)]))[0]
