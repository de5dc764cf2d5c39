"""Reading and writing files: YAML mappings with checked numbers, atomic writes (nothing
partial on failure) and numbers that round-trip."""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from optcal.exceptions import DataError


def _temporary_beside(path: Path) -> tuple[int, str]:
    """A temporary file in the folder of ``path`` (created if needed); bad paths are
    DataError."""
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


def _fsync_folder(folder: Path) -> None:
    """Flush a folder's entries (the renames) to disk, where the system allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_texts(files: dict[str | Path, str | bytes]) -> None:
    """Write several files all or none: every text (or bytes: a PDF) goes to a temporary file
    first, flushed to disk, and the renames happen only once all of them are written."""
    temps: list[tuple[str, Path]] = []
    try:
        for path, text in files.items():
            path = Path(path)
            fd, tmp = _temporary_beside(path)
            temps.append((tmp, path))
            data = text if isinstance(text, bytes) else text.encode("utf-8")
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, _umask_mode())  # mkstemp makes 0600 files
        for tmp, path in temps:
            os.replace(tmp, path)
        for folder in {path.parent for _, path in temps}:
            _fsync_folder(folder)
    finally:
        for tmp, _ in temps:
            if os.path.exists(tmp):
                os.unlink(tmp)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Binary counterpart of ``atomic_write_text`` (PDFs)."""
    atomic_write_texts({path: data})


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


# --------------------------------------------------------------------- reading YAML
def number_value(file: str, key: str, value: Any) -> float:
    """A finite number read from a YAML value (int, float or numeric text); DataError
    naming the file and the key otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise DataError(file, key=key, reason=f"'{value}' is not a number") from None
        else:
            raise DataError(file, key=key, reason=f"{value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise DataError(file, key=key, reason=f"{value} is not a finite number")
    return value


def vector_value(file: str, key: str, value: Any, size: int = 3) -> tuple[float, ...]:
    """A list of ``size`` finite numbers read from a YAML value; DataError otherwise."""
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise DataError(file, key=key,
                        reason=f"must be a list of {size} numbers, got {value!r}")
    return tuple(number_value(file, f"{key}[{k}]", v) for k, v in enumerate(value))


def check_keys(file: str, where: str, mapping: dict, known: tuple[str, ...]) -> None:
    """DataError naming the first key of ``mapping`` (the YAML mapping at ``where``, "" for
    the top level) that is not in ``known``, with the closest known key (a typo such as
    ``rqy`` for ``rpy`` is never silently ignored)."""
    import difflib

    for key in mapping:
        if key in known:
            continue
        name = str(key)
        if not name.isprintable() or name.strip() != name or not name:
            name = repr(name)  # a key with a line break or blanks, shown as written
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
        hint = f"did you mean '{close[0]}'?" if close else f"known keys: {', '.join(known)}"
        raise DataError(file, f"unknown key ({hint})",
                        key=f"{where}.{name}" if where else name)


def mapping_value(file: str, key: str, value: Any, known: tuple[str, ...] | None = None, *,
                  what: str = "a mapping", non_empty: bool = False) -> dict:
    """A required YAML mapping (the value at ``key``, None when the key is absent) whose keys
    are among ``known``; DataError naming ``key`` when it is missing, not a mapping, or
    empty (``non_empty``): "must be ``what``"."""
    if value is None:
        raise DataError(file, "missing required key", key=key)
    if not isinstance(value, dict) or (non_empty and not value):
        raise DataError(file, f"must be {what}", key=key)
    if known is not None:
        check_keys(file, key, value, known)
    return value


def load_yaml_mapping(path: str | Path, what: str) -> dict:
    """Read a YAML file that must hold a mapping; DataError naming the file otherwise."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise DataError(str(path), f"{what} file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(str(path), f"cannot read the {what} file ({exc})") from None
    if not text.strip():
        raise DataError(str(path), f"the {what} file is empty")
    try:
        doc = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise DataError(str(path), f"not valid YAML ({problem})", line=line) from None
    if not isinstance(doc, dict):
        raise DataError(str(path), f"the {what} file must be a YAML mapping")
    return doc


def exact_angle(value: float, unit: str) -> float:
    """An internal angle (rad) in the file's unit, chosen so that reading it back gives
    ``value`` exactly whenever a nearby double does (the reader multiplies by pi/180)."""
    if unit == "rad":
        return float(value)
    to_rad = math.pi / 180.0
    guess = float(value) / to_rad
    candidates = [guess]
    up = down = guess
    for _ in range(4):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        candidates += [up, down]
    exact = [c for c in candidates if c * to_rad == value]
    # of the doubles that read back exactly, the one with the shortest text (30.0, not
    # 29.999999999999996)
    return min(exact, key=lambda c: len(repr(c))) if exact else guess


def file_sha256(path: str | Path | None) -> str | None:
    """The SHA-256 (hex) of the file's bytes; None when there is no file to read."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest() if path else None
    except OSError:
        return None
