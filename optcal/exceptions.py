"""The errors optcal raises. One root, a few children that carry data."""

from __future__ import annotations


class OptcalError(Exception):
    """Root of every error optcal raises on purpose."""


class DataError(OptcalError):
    """Bad input in a file: names the file, the 1-based line and the column of a table or
    the key of a YAML file (``tool.xyz``, ``joints[2].type``)."""

    def __init__(self, file: str | None, reason: str, line: int | None = None,
                 column: str | None = None, key: str | None = None):
        self.file = None if file is None else str(file)
        self.line = line
        self.column = column
        self.key = key
        self.reason = " ".join(str(reason).splitlines())  # messages are one line
        where = []
        if self.file is not None:
            where.append(self.file)
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column '{column}'")
        if key is not None:
            where.append(f"key '{key}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {self.reason}" if prefix else self.reason)


class ModelError(OptcalError):
    """A robot model that cannot be used as asked (wrong sizes, unknown parameter, ...)."""


class UnidentifiableError(OptcalError):
    """Nothing (or not what was asked) can be identified from the data."""

    def __init__(self, names: list[str] | tuple[str, ...], why: str):
        self.names = tuple(names)
        self.why = why
        listed = ", ".join(self.names) if self.names else "(none)"
        super().__init__(f"{why}: {listed}")


class PlanningError(OptcalError):
    """A hole (or placement) for which no plan can be made."""

    def __init__(self, hole: str | None, reason: str):
        self.hole = hole
        self.reason = reason
        super().__init__(f"hole {hole}: {reason}" if hole is not None else reason)
