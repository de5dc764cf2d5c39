"""Mapped CasADi functions evaluated straight into numpy arrays.

Converting large CasADi DM results to numpy goes through Python lists; for 10,000 touches that
costs more than the evaluation. ``Buffered`` maps a function over ``count`` columns once and
evaluates it with CasADi's function buffer into preallocated C-ordered arrays: an input or
output of CasADi shape (rows, cols) is the numpy array of shape (cols, rows) (column-major
storage), so a per-column 3-vector over N columns is (N, 3) and a 3 x m Jacobian per column
is (N, m, 3). An argument given for one column only is repeated for all. Every output must be
dense (wrap it in ``casadi.densify``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Buffered:
    """``fun`` mapped over ``count`` columns, evaluated into numpy (outputs are copied)."""

    def __init__(self, fun: ca.Function, count: int):
        self.fun = fun.map(count, "serial")
        self.count = count
        for k in range(self.fun.n_out()):
            if not self.fun.sparsity_out(k).is_dense():
                raise ValueError(f"output {self.fun.name_out(k)} of {fun.name()} is sparse")
        self._buffer, self._eval = self.fun.buffer()
        self._out = []
        for k in range(self.fun.n_out()):
            rows, cols = self.fun.size_out(k)
            arr = np.zeros((cols, rows))
            self._buffer.set_res(k, memoryview(arr))
            self._out.append(arr)
        self._args: list[np.ndarray] = []
        self._sizes = [self.fun.size_in(k) for k in range(self.fun.n_in())]

    def __call__(self, *args) -> list[np.ndarray]:
        self._args = []
        for k, a in enumerate(args):
            rows, cols = self._sizes[k]
            a = np.asarray(a, dtype=float)
            if a.size * self.count == rows * cols:  # one column for all: repeat it
                a = np.broadcast_to(a.reshape(1, -1), (self.count, a.size))
            arr = np.ascontiguousarray(a.reshape(cols, rows))
            self._args.append(arr)
            self._buffer.set_arg(k, memoryview(arr))
        self._eval()
        return [o.copy() for o in self._out]


CHUNK = 1024  # above this many columns, evaluate in chunks of this size


class Chunked:
    """``fun`` over ``count`` > CHUNK columns, as ``Buffered`` (same arguments and outputs),
    evaluated CHUNK columns at a time by one cached ``Buffered`` (the last chunk padded by
    repeating its last column). Building ``fun.map(count)`` for every new data size cost
    about 60 ms per function at 10k touches; the chunk's map is built once."""

    def __init__(self, fun: ca.Function, count: int):
        self.count = count
        self.inner = buffered(fun, CHUNK)
        self._in = [fun.size_in(k) for k in range(fun.n_in())]
        self._out = [fun.size_out(k) for k in range(fun.n_out())]

    def __call__(self, *args) -> list[np.ndarray]:
        N = self.count
        per = []
        for k, a in enumerate(args):
            rows, cols = self._in[k]
            a = np.asarray(a, dtype=float)
            per.append(a.size != rows * cols)  # False: one column for all
            if per[-1]:
                args = args[:k] + (a.reshape(N, rows * cols),) + args[k + 1:]
        outs: list[list[np.ndarray]] = [[] for _ in self._out]
        for start in range(0, N, CHUNK):
            stop = min(start + CHUNK, N)
            part = []
            for a, p in zip(args, per, strict=True):
                if not p:
                    part.append(a)
                    continue
                block = a[start:stop]
                if stop - start < CHUNK:
                    block = np.concatenate([block, np.repeat(block[-1:], CHUNK - len(block),
                                                             axis=0)])
                part.append(block)
            for k, o in enumerate(self.inner(*part)):
                cols = self._out[k][1]
                outs[k].append(o[:cols * (stop - start)])
        return [np.concatenate(o, axis=0) for o in outs]


_CACHE: dict[tuple[int, int], tuple[ca.Function, Buffered | Chunked]] = {}


def buffered(fun: ca.Function, count: int) -> Buffered | Chunked:
    """The (cached) ``Buffered`` of ``fun`` over ``count`` columns (``Chunked`` above
    CHUNK columns)."""
    key = (id(fun), count)
    hit = _CACHE.get(key)
    if hit is None:
        if len(_CACHE) > 64:
            _CACHE.clear()
        hit = (fun, Buffered(fun, count) if count <= CHUNK else Chunked(fun, count))
        _CACHE[key] = hit
    return hit[1]
