"""Observations: what a row of data measures and which nuisance unknowns it brings.

One module per kind, each one class that knows its residual, its information, its hold-out
grouping and its live check (``optcal.observations.base`` says what each of these is):

- ``HolePoints`` (``hole_points``): all touches of a hole are at one unknown point,
  ``c_i = nu_g`` (3 unknowns per hole);
- ``PlatePattern`` (``plate_pattern``): the known hole pattern, one unknown pose per
  placement, ``c_i = R(v_g) R0_g a_i + t_g`` with ``a_i`` the seated sphere centre of the
  touch's hole in the plate frame (6 unknowns per placement, ``rigid``);
- ``InstrumentPoints`` (``instrument_points``): points measured by an external instrument
  (laser tracker) in its own frame, one unknown instrument pose per set-up, the same form with
  ``a_i`` the measured point;
- ``InstrumentPoses`` (``instrument_poses``): 6D rows (position and orientation) of such an
  instrument, one unknown pose per set-up and the target frame's unknown rotation relative
  to the flange (9 unknowns per set-up), each row a position row and three orientation rows.
- ``PlaneTouches`` (``plane_touches``): touches resting on a flat face, one unknown plane per
  face and placement (3 unknowns), each row measured along the plane's normal only; a face
  the plate file declares moves instead with its placement's pose (``PlatePattern``).

``registry`` lists the kinds and builds them from data (``observations_of``, ``kind_named``,
``touch_kind``); ``ObservationSet`` stacks several. Identification, identifiability, the
uncertainty, hold-out, capture's checks and planning's information go through this interface
and never ask which kind they hold.
"""

from optcal.observations.base import Observation, group_means, group_rows, indices_of
from optcal.observations.hole_points import (
    MIN_ORIENTATION_SPREAD_DEG,
    PRISMATIC_REFERENCE_MM,
    HolePoints,
    orientation_spread,
)
from optcal.observations.instrument_points import InstrumentPoints
from optcal.observations.instrument_poses import InstrumentPoses
from optcal.observations.observation_set import ObservationSet
from optcal.observations.plane_touches import PlaneTouches, best_plane, flatness
from optcal.observations.plate_pattern import PlatePattern, check_plate
from optcal.observations.registry import KINDS, kind_named, observations_of, touch_kind
from optcal.observations.rigid import RigidPoses

__all__ = ["KINDS", "MIN_ORIENTATION_SPREAD_DEG", "PRISMATIC_REFERENCE_MM", "HolePoints",
           "InstrumentPoints", "InstrumentPoses", "Observation", "ObservationSet",
           "PlaneTouches", "PlatePattern", "RigidPoses", "best_plane", "check_plate",
           "flatness", "group_means", "group_rows", "indices_of", "kind_named",
           "observations_of", "orientation_spread", "touch_kind"]
