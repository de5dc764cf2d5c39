"""Writing files: atomically (nothing partial on failure) and with numbers that round-trip."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def _temporary_beside(path: Path) -> tuple[int, str]:
    """A temporary file in the folder of ``path`` (created if needed); bad paths are
    DataError."""
    from optcal.exceptions import DataError

    if path.is_dir():
        raise DataError(str(path), "is a folder: give a file name to write")
    folder = path.parent if str(path.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        return tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise DataError(str(path), f"cannot write here ({exc.strerror or exc})") from None


def _umask_mode() -> int:
    """The mode a plain ``open()`` would give a new file (0o666 minus the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    atomic_write_texts({path: text})


def atomic_write_texts(files: dict[str | Path, str]) -> None:
    """Write several files all or none: every text goes to a temporary file first, and the
    renames happen only once all of them are written."""
    temps: list[tuple[str, Path]] = []
    try:
        for path, text in files.items():
            path = Path(path)
            fd, tmp = _temporary_beside(path)
            temps.append((tmp, path))
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
            os.chmod(tmp, _umask_mode())  # mkstemp makes 0600 files
        for tmp, path in temps:
            os.replace(tmp, path)
    finally:
        for tmp, _ in temps:
            if os.path.exists(tmp):
                os.unlink(tmp)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Binary counterpart of ``atomic_write_text`` (PDFs)."""
    path = Path(path)
    fd, tmp = _temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, _umask_mode())  # mkstemp makes 0600 files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def to_plain(obj: Any) -> Any:
    """Numpy scalars and arrays to Python floats/ints/lists, recursively (for YAML/JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_plain(v) for v in obj.tolist()]
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def dump_yaml(doc: Any) -> str:
    """YAML text; PyYAML writes floats with ``repr``, which round-trips a double exactly."""
    import yaml

    return yaml.safe_dump(to_plain(doc), sort_keys=False, default_flow_style=None, width=100)
