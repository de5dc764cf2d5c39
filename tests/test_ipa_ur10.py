"""The shared IPA UR10 tracker series (datasets/ipa_ur10) through the default flags: one
tracker set-up is enough for the joint-term choice, the real touch the model with terms
would exclude is kept (excluding it does not pay on held-out poses), and the held-out
series is predicted as the benchmark's target says."""

from __future__ import annotations

import warnings

import pytest

from benchmarks.ipa_ur10 import measurements, nominal, read_series, rigid_rms
from optcal.identify import identify


@pytest.fixture(scope="module")
def fitted_on_b():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(nominal(), measurements(("B",)))


def test_reader_leaves_out_the_stale_repeats():
    q, p, stale = read_series("B")
    assert len(q) == 1493 and stale == [534, 1065]


def test_one_set_up_chooses_joint_terms_by_joint_space_folds(fitted_on_b):
    choice = fitted_on_b.fit["choices"]["terms"]
    assert choice["folds"] == "joint-space regions"
    assert "compliance" in choice["chosen"]
    new = fitted_on_b.validation["new_poses"]
    assert 0.3 < new["predicted_rms_mm"] < 0.6 and new["spread_mm"] > 0


def test_a_real_touch_is_excluded_only_where_that_pays(fitted_on_b):
    loss = fitted_on_b.fit["choices"]["loss"]
    assert loss["chosen"].endswith("every point kept"), loss
    assert loss["kept_touches"] and not fitted_on_b.outliers


def test_the_other_series_is_predicted_within_the_target(fitted_on_b):
    geometry = identify(nominal(), measurements(("B",)), terms=())
    assert rigid_rms(fitted_on_b.robot, "C") <= 0.51
    assert rigid_rms(fitted_on_b.robot, "C") < rigid_rms(geometry.robot, "C")
