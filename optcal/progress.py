"""Progress bars on standard error for work longer than about two seconds."""

from __future__ import annotations

import os
import sys


class Progress:
    """A counter bar (tqdm) that appears only after ``delay`` seconds.

    ``OPTCAL_NO_PROGRESS=1`` in the environment turns every bar off.
    """

    def __init__(self, total: int, desc: str, unit: str = "it", delay: float = 2.0):
        from tqdm import tqdm

        disable = os.environ.get("OPTCAL_NO_PROGRESS", "") not in ("", "0")
        self._bar = tqdm(total=total, desc=desc, unit=unit, delay=delay, file=sys.stderr,
                         leave=False, disable=disable, dynamic_ncols=True)
        self._done = 0

    def update_to(self, done: int, total: int | None = None) -> None:
        """Set the count to ``done`` (callable as ``progress(done, total)``)."""
        if total is not None and total != self._bar.total:
            self._bar.total = total
        self._bar.update(done - self._done)
        self._done = done

    __call__ = update_to

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
