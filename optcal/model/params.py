"""The parameter vector of an MDH robot: names, kinds, units and named slices.

Order (P = 5n + 9 geometric entries): for each row i = 1..n ``alpha_i, a_i, theta_i, d_i,
beta_i``; then ``tool_x, tool_y, tool_z``; then ``base_x, base_y, base_z, base_roll,
base_pitch, base_yaw``. A layout with joint terms (``optcal.model.joint_terms``) appends, for its
term joints j (revolute), ``compliance_j`` (rad/Nm), then ``hsin_j``, ``hcos_j``, ``h2sin_j``,
``h2cos_j`` (rad: first and second harmonics).
Internal units: angles in rad, lengths in mm. Code indexes the vector through
``ParameterLayout`` (``layout.row(i)``, ``layout.tool``, ``layout.base_xyz``,
``layout.terms``, ...), never by hand-written offsets.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import numpy as np

from optcal.exceptions import ModelError

ROW_PARAMS = ("alpha", "a", "theta", "d", "beta")
TOOL_PARAMS = ("tool_x", "tool_y", "tool_z")
BASE_PARAMS = ("base_x", "base_y", "base_z", "base_roll", "base_pitch", "base_yaw")
ANGLE_ROW_PARAMS = ("alpha", "theta", "beta")
TERM_PARAMS = ("compliance", "hsin", "hcos", "h2sin", "h2cos")
# the gravity torque at which a compliance column is compared with an angle's (N m)
COMPLIANCE_TORQUE_NM = 10.0


class Kind(enum.Enum):
    LENGTH = "length"  # mm
    ANGLE = "angle"  # rad
    COMPLIANCE = "compliance"  # rad per N m

    @property
    def unit(self) -> str:
        return {Kind.LENGTH: "mm", Kind.ANGLE: "rad", Kind.COMPLIANCE: "rad/Nm"}[self]


@dataclass(frozen=True)
class ParameterLayout:
    """Names, kinds and slices of the entries of a parameter vector."""

    n_joints: int
    names: tuple[str, ...]
    kinds: tuple[Kind, ...]
    include_base: bool = True
    term_joints: tuple[int, ...] = ()  # 1-based rows with joint terms (revolute)

    def __len__(self) -> int:
        return len(self.names)

    # ----------------------------------------------------------------- slices
    def row(self, i: int) -> slice:
        """The 5 entries (alpha, a, theta, d, beta) of MDH row i (1-based)."""
        if not 1 <= i <= self.n_joints:
            raise ModelError(f"row {i} out of range 1..{self.n_joints}")
        return slice(5 * (i - 1), 5 * i)

    @property
    def rows(self) -> slice:
        """Every row's entries (5n)."""
        return slice(0, 5 * self.n_joints)

    @property
    def tool(self) -> slice:
        """tool_x, tool_y, tool_z."""
        return slice(5 * self.n_joints, 5 * self.n_joints + 3)

    @property
    def joint_and_tool(self) -> slice:
        """Every entry but the base's (5n + 3)."""
        return slice(0, 5 * self.n_joints + 3)

    @property
    def base(self) -> slice:
        """The 6 base entries (xyz, then rpy)."""
        self._need_base()
        return slice(5 * self.n_joints + 3, 5 * self.n_joints + 9)

    @property
    def base_xyz(self) -> slice:
        self._need_base()
        return slice(5 * self.n_joints + 3, 5 * self.n_joints + 6)

    @property
    def base_rpy(self) -> slice:
        self._need_base()
        return slice(5 * self.n_joints + 6, 5 * self.n_joints + 9)

    def _need_base(self) -> None:
        if not self.include_base:
            raise ModelError("this parameter layout has no base entries")

    @property
    def geometric(self) -> slice:
        """The MDH entries (rows, tool and, with the base, the base): what the kinematic
        functions take."""
        return slice(0, 5 * self.n_joints + (9 if self.include_base else 3))

    @property
    def terms(self) -> slice:
        """The joint-term entries (empty without term joints)."""
        start = self.geometric.stop
        return slice(start, start + len(TERM_PARAMS) * len(self.term_joints))

    def term(self, key: str) -> slice:
        """The entries of one term kind (``TERM_PARAMS``), over term_joints."""
        k, m = TERM_PARAMS.index(key), len(self.term_joints)
        start = self.geometric.stop + k * m
        return slice(start, start + m)

    def base_indices(self) -> np.ndarray:
        """Indices of the base entries."""
        return np.arange(len(self))[self.base]

    # ----------------------------------------------------------------- names
    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ModelError(f"unknown parameter '{name}' (known: {', '.join(self.names)})") \
                from None

    def indices(self, names) -> np.ndarray:
        return np.array([self.index(n) for n in names], dtype=int)

    def row_of(self, name: str) -> int | None:
        """The 1-based MDH row of a joint parameter (or joint term), None for tool and base
        parameters."""
        for key in ROW_PARAMS + TERM_PARAMS:
            if name.startswith(key) and name[len(key):].isdigit():
                return int(name[len(key):])
        return None

    # ----------------------------------------------------------------- units
    def is_angle(self) -> np.ndarray:
        return np.array([k is Kind.ANGLE for k in self.kinds], dtype=bool)

    def is_length(self) -> np.ndarray:
        return np.array([k is Kind.LENGTH for k in self.kinds], dtype=bool)

    def is_compliance(self) -> np.ndarray:
        return np.array([k is Kind.COMPLIANCE for k in self.kinds], dtype=bool)

    def scales(self, angle_scale: float) -> np.ndarray:
        """Column scales to common units: 1 for mm, ``angle_scale`` (rad per mm) for angles,
        ``angle_scale / COMPLIANCE_TORQUE_NM`` for compliances."""
        return np.select([self.is_angle(), self.is_compliance()],
                         [float(angle_scale), float(angle_scale) / COMPLIANCE_TORQUE_NM], 1.0)

    def display_units(self) -> tuple[str, ...]:
        """Units used in tables for people: mm, deg and deg/Nm."""
        return tuple({Kind.LENGTH: "mm", Kind.ANGLE: "deg", Kind.COMPLIANCE: "deg/Nm"}[k]
                     for k in self.kinds)

    def _in_degrees(self) -> np.ndarray:
        return self.is_angle() | self.is_compliance()

    def to_display(self, values: np.ndarray) -> np.ndarray:
        """Internal values (mm, rad, rad/Nm) to display values (mm, deg, deg/Nm)."""
        return np.where(self._in_degrees(), np.degrees(values), values)


@functools.lru_cache(maxsize=32)
def layout_for(n_joints: int, include_base: bool = True,
               term_joints: tuple[int, ...] = ()) -> ParameterLayout:
    """The layout of a robot with ``n_joints`` MDH rows (and joint terms on the 1-based rows
    ``term_joints``, which needs the base)."""
    names: list[str] = []
    kinds: list[Kind] = []
    for i in range(1, n_joints + 1):
        for key in ROW_PARAMS:
            names.append(f"{key}{i}")
            kinds.append(Kind.ANGLE if key in ANGLE_ROW_PARAMS else Kind.LENGTH)
    names += TOOL_PARAMS
    kinds += [Kind.LENGTH] * 3
    if include_base:
        names += BASE_PARAMS
        kinds += [Kind.LENGTH] * 3 + [Kind.ANGLE] * 3
    elif term_joints:
        raise ModelError("a layout with joint terms needs the base entries")
    term_joints = tuple(int(j) for j in term_joints)
    if any(not 1 <= j <= n_joints for j in term_joints) or \
            list(term_joints) != sorted(set(term_joints)):
        raise ModelError(f"term joints {term_joints} are not increasing rows of 1..{n_joints}")
    for key in TERM_PARAMS:
        names += [f"{key}{j}" for j in term_joints]
        kinds += [Kind.COMPLIANCE if key == "compliance" else Kind.ANGLE] * len(term_joints)
    return ParameterLayout(n_joints, tuple(names), tuple(kinds), include_base, term_joints)
