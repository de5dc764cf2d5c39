"""Several observations over consecutive rows and their stacked nuisance unknowns: the
bookkeeping every user of several kinds shares."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optcal.observations.base import Observation


@dataclass(frozen=True)
class ObservationSet:
    """Observations over consecutive rows (the first ``len(observations[0])`` rows are the
    first observation's, and so on), and their nuisance unknowns stacked in the same order:
    the bookkeeping every user of several observations shares."""

    observations: tuple[Observation, ...]

    def __iter__(self):
        return iter(self.observations)

    def __len__(self) -> int:
        return len(self.observations)

    @property
    def n_rows(self) -> int:
        return sum(len(o) for o in self.observations)

    @property
    def n_nuisance(self) -> int:
        return sum(o.n_nuisance for o in self.observations)

    @property
    def spans(self) -> tuple[slice, ...]:
        """The rows of each observation."""
        out, start = [], 0
        for o in self.observations:
            out.append(slice(start, start + len(o)))
            start += len(o)
        return tuple(out)

    @property
    def nuisance_spans(self) -> tuple[slice, ...]:
        """Each observation's entries in the stacked nuisance vector."""
        out, start = [], 0
        for o in self.observations:
            out.append(slice(start, start + o.n_nuisance))
            start += o.n_nuisance
        return tuple(out)

    def nuisance0(self) -> np.ndarray:
        """The stacked start values (flat)."""
        return np.concatenate([o.nuisance0.ravel() for o in self.observations]) \
            if self.observations else np.zeros(0)

    def parts(self, nuisance: np.ndarray) -> list[np.ndarray]:
        """The stacked nuisance vector split per observation, each (G, n_local)."""
        nuisance = np.asarray(nuisance, dtype=float)
        return [nuisance[s].reshape(-1, o.n_local)
                for o, s in zip(self.observations, self.nuisance_spans, strict=True)]

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        """Targets (N, 3) of every row for the stacked nuisance vector."""
        parts = self.parts(nuisance)
        if not parts:
            return np.zeros((0, 3))
        return np.concatenate([o.targets(v) for o, v in zip(self.observations, parts,
                                                             strict=True)])

    def eliminate(self, J: np.ndarray, targets: np.ndarray,
                  used: np.ndarray | None = None) -> np.ndarray:
        """The Jacobian (N', 3, P) of the used rows (default all) with every observation's
        nuisance projected out of its groups."""
        out = []
        for o, s in zip(self.observations, self.spans, strict=True):
            keep = np.ones(len(o), dtype=bool) if used is None else np.asarray(used)[s]
            if not keep.any():
                continue
            sub = o.subset(np.flatnonzero(keep))
            out.append(sub.eliminate(J[s][keep], targets[s][keep]))
        if not out:
            return np.zeros((0,) + np.shape(J)[1:])
        return np.concatenate(out)

    def subset(self, rows: np.ndarray) -> ObservationSet:
        """The same observations (same groups and nuisance layout) on a subset of the rows
        (indices in the set's row order, increasing)."""
        rows = np.asarray(rows, dtype=int)
        parts = []
        for o, s in zip(self.observations, self.spans, strict=True):
            mine = rows[(rows >= s.start) & (rows < s.stop)] - s.start
            parts.append(o.subset(mine))
        return ObservationSet(tuple(parts))

    def _stacked(self, method: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
        parts = [getattr(o, method)() for o in self.observations]
        return np.concatenate(parts) if parts else np.zeros((0,) + shape, dtype=dtype)

    def probe_scale(self) -> np.ndarray:
        """(N,) every row's ``Observation.probe_scale``."""
        return self._stacked("probe_scale", ())

    def flange_offset(self) -> np.ndarray:
        """(N, 3) every row's ``Observation.flange_offset``."""
        return self._stacked("flange_offset", (3,))

    def position_rows(self) -> np.ndarray:
        """(N,) bool every row's ``Observation.position_rows``."""
        return self._stacked("position_rows", (), bool)

    def residual_dims(self) -> np.ndarray:
        """Degrees of freedom (N,) of each row's residual (``Observation.residual_dims``)."""
        return self._stacked("residual_dims", (), int)

    def row_groups(self) -> np.ndarray:
        """A group label (N,) per row, unique across the observations."""
        out, offset = [], 0
        for o in self.observations:
            out.append(o.group + offset)
            offset += o.n_groups
        return np.concatenate(out) if out else np.zeros(0, dtype=int)

    def fixes_scale(self, robot, q: np.ndarray) -> bool:
        """Whether the rows give a length reference (see ``Observation.fixes_scale``)."""
        return any(o.fixes_scale(robot, q[s])
                   for o, s in zip(self.observations, self.spans, strict=True))

    def holdout_groups(self) -> np.ndarray:
        """A label (N,) per row of the rows held out together (``Observation.holdout_groups``),
        unique across the observations."""
        out, offset = [], 0
        for o in self.observations:
            labels = o.holdout_groups()
            out.append(labels + offset)
            offset += int(labels.max()) + 1 if labels.size else 0
        return np.concatenate(out) if out else np.zeros(0, dtype=int)
