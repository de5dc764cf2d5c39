"""A study's checkpoint: its trial outcomes appended to a file as they come.

JSON lines: the first names the study (``fingerprint``: a digest of everything a trial's
numbers depend on), every other is one ``TrialOutcome``. Each line goes to the file in one
``write`` on a descriptor opened for appending, then ``fsync``: a study killed at any moment
leaves whole lines and at most one torn last line, which is dropped when the file is read.
Floats are written by ``json`` (shortest repr), so they read back bit for bit and a study
resumed on its checkpoint ends with the same STUDY.json as one that was never stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from optcal.exceptions import DataError
from optcal.study.trial import StudySpec, TrialOutcome

FORMAT = "optcal-study-checkpoint/1"


def fingerprint(spec: StudySpec) -> str:
    """A digest (hex) of what the trials' numbers depend on: the seed, the settings, the
    nominal robot, the plates, the arms (their plans) and the scoring configurations."""
    h = hashlib.sha256()

    def add(value) -> None:
        if isinstance(value, np.ndarray):
            h.update(np.ascontiguousarray(value, dtype=float).tobytes())
        else:
            h.update(json.dumps(value, sort_keys=True, default=str).encode())

    add([spec.seed, spec.settings.to_dict(), spec.robot.name, spec.plate.name, spec.jit])
    add(np.asarray(spec.robot.parameters()))
    for arm in spec.arms:
        add([arm.name, arm.label, type(arm.touching).__name__])
        plate = arm.plate or spec.plate
        add([plate.name, list(plate.placements)])
        for name in plate.placements:
            add(np.asarray(plate.seated_points_world(name)))
        for key, value in sorted(vars(arm.touching).items()):
            if isinstance(value, dict):
                for k in sorted(value):
                    add([key, list(k)])
                    add(np.asarray(value[k]))
            else:
                add([key, value])
    for sets in spec.score:
        for name in sorted(sets):
            add(name)
            add(np.asarray(sets[name]))
    return h.hexdigest()


class Checkpoint:
    """The checkpoint file ``path`` of the study ``spec``."""

    def __init__(self, path: str | Path, spec: StudySpec):
        self.path = Path(path)
        self.study = fingerprint(spec)
        self._fd: int | None = None

    def load(self) -> dict[tuple[int, int], TrialOutcome]:
        """The outcomes already recorded, by (arm, k) (none when the file does not exist);
        a torn last line is cut off the file. DataError when it is another study's."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        whole = data[:data.rfind(b"\n") + 1]
        lines = whole.decode().splitlines()
        if not lines:
            return {}
        try:
            head = json.loads(lines[0])
        except json.JSONDecodeError:
            head = {}
        if head.get("format") != FORMAT:
            raise DataError(str(self.path), "not an optcal study checkpoint", line=1)
        if head.get("study") != self.study:
            raise DataError(str(self.path), "this checkpoint is of another study (seed, "
                            "settings, robot, plate or plans differ)", line=1)
        if len(whole) != len(data):
            os.truncate(self.path, len(whole))
        fields = {f.name for f in dataclasses.fields(TrialOutcome)}
        out = {}
        for number, line in enumerate(lines[1:], start=2):
            try:
                row = json.loads(line)
                outcome = TrialOutcome(**{k: row[k] for k in fields if k in row})
            except (json.JSONDecodeError, TypeError, KeyError):
                raise DataError(str(self.path), "not a trial outcome", line=number) from None
            out[(outcome.arm, outcome.k)] = outcome
        return out

    def append(self, outcome: TrialOutcome) -> None:
        """Record one outcome (the header first, when the file is new or empty)."""
        if self._fd is None:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            if os.fstat(self._fd).st_size == 0:
                self._write({"format": FORMAT, "study": self.study})
        self._write(dataclasses.asdict(outcome))

    def _write(self, doc: dict) -> None:
        os.write(self._fd, (json.dumps(doc) + "\n").encode())
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
