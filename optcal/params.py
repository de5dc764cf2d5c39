"""The named parameter vector of an MDH robot.

Order: ``alpha1, a1, theta1, d1, beta1, ..., alphan, an, thetan, dn, betan, tool_x, tool_y,
tool_z, base_x, base_y, base_z, base_roll, base_pitch, base_yaw``. Rows are 1-based. Inside
optcal angles are in rad and lengths in mm.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from optcal.exceptions import ModelError

ROW_PARAMS = ("alpha", "a", "theta", "d", "beta")
TOOL_PARAMS = ("tool_x", "tool_y", "tool_z")
BASE_PARAMS = ("base_x", "base_y", "base_z", "base_roll", "base_pitch", "base_yaw")


class Kind(enum.Enum):
    LENGTH = "length"  # mm
    ANGLE = "angle"  # rad

    @property
    def unit(self) -> str:
        return "mm" if self is Kind.LENGTH else "rad"


@dataclass(frozen=True)
class ParameterLayout:
    """Names and kinds of the entries of a parameter vector."""

    names: tuple[str, ...]
    kinds: tuple[Kind, ...]

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ModelError(f"unknown parameter '{name}' (known: {', '.join(self.names)})") \
                from None

    def indices(self, names) -> np.ndarray:
        return np.array([self.index(n) for n in names], dtype=int)

    def is_angle(self) -> np.ndarray:
        return np.array([k is Kind.ANGLE for k in self.kinds], dtype=bool)

    def scales(self, length_scale: float) -> np.ndarray:
        """Column scales to common units: 1 for mm, ``length_scale`` (mm/rad) for angles."""
        return np.where(self.is_angle(), float(length_scale), 1.0)

    def display_units(self) -> tuple[str, ...]:
        """Units used in tables for people: mm and deg."""
        return tuple("deg" if k is Kind.ANGLE else "mm" for k in self.kinds)

    def to_display(self, values: np.ndarray) -> np.ndarray:
        """Internal values (mm, rad) to display values (mm, deg)."""
        return np.where(self.is_angle(), np.degrees(values), values)

    def row_of(self, name: str) -> int | None:
        """The 1-based MDH row of a joint parameter, None for tool and base parameters."""
        for key in ROW_PARAMS:
            if name.startswith(key) and name[len(key):].isdigit():
                return int(name[len(key):])
        return None


def layout_for(n_joints: int, include_base: bool = True) -> ParameterLayout:
    """The layout of a robot with ``n_joints`` MDH rows."""
    names: list[str] = []
    kinds: list[Kind] = []
    for i in range(1, n_joints + 1):
        for key in ROW_PARAMS:
            names.append(f"{key}{i}")
            kinds.append(Kind.ANGLE if key in ("alpha", "theta", "beta") else Kind.LENGTH)
    names += TOOL_PARAMS
    kinds += [Kind.LENGTH] * 3
    if include_base:
        names += BASE_PARAMS
        kinds += [Kind.LENGTH] * 3 + [Kind.ANGLE] * 3
    return ParameterLayout(tuple(names), tuple(kinds))
