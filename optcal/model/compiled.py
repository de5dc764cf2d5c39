"""CasADi functions compiled to C and evaluated row by row over many inputs.

``compiled(fun, shared)`` generates C code for ``fun`` (``casadi.CodeGenerator``), appends a
small loop that calls it once per row, compiles it with the system C compiler and loads it
with ``ctypes``. The result is cached on disk under a hash of the generated source (and the
compiler command), so a function is compiled once per machine: later processes only load it.
It is called like ``optcal.model.buffered.Buffered``: every input is an (N, size) array of rows
(an input listed in ``shared`` is one row for all), every output an (N, size) array, a row
being CasADi's column-major storage of the matrix.

Settings (environment):

- ``OPTCAL_JIT=0`` turns compilation off (``compiled`` returns None: callers use the
  CasADi virtual machine);
- ``OPTCAL_CACHE_DIR`` the cache folder (default ``$XDG_CACHE_HOME/optcal/jit`` or
  ``~/.cache/optcal/jit``);
- ``CC`` the compiler (default ``cc``, then ``gcc``).

Without a compiler, or when compiling or loading fails, ``compiled`` logs why and returns
None; nothing else changes. A compile takes about 0.2-0.4 s (``-O1``), once per function
(the sphere Jacobian of ``optcal.model.kinematics.SphereJacobian``: one per joint structure, the
robot's parameters are an input). A ``Compiled`` keeps its last inputs' pointers: one thread
at a time per instance.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)

FLAGS = ("-O1", "-fPIC", "-shared")  # -O2 ran no faster here and compiled 1.6x slower
ENTRY = "optcal_rows"

_DRIVER = """
/* optcal: evaluate {name} once per row. in[k] + i * in_step[k] is row i of input k. */
CASADI_SYMBOL_EXPORT int {entry}(long long n, const casadi_real** in, const long long* in_step,
                                 casadi_real** out, const long long* out_step) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int iw[{sz_iw}];
  casadi_real w[{sz_w}];
  long long i;
  int k;
  for (k = 0; k < {sz_arg}; ++k) arg[k] = 0;
  for (k = 0; k < {sz_res}; ++k) res[k] = 0;
  for (i = 0; i < n; ++i) {{
    for (k = 0; k < {n_in}; ++k) arg[k] = in[k] + i * in_step[k];
    for (k = 0; k < {n_out}; ++k) res[k] = out[k] ? out[k] + i * out_step[k] : 0;
    if ({name}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
"""


def enabled() -> bool:
    """Whether compilation is allowed (``OPTCAL_JIT`` is not ``0``/``off``/``false``)."""
    return os.environ.get("OPTCAL_JIT", "1").strip().lower() not in ("0", "off", "false", "no")


def cache_dir() -> Path:
    """The folder of compiled functions (``OPTCAL_CACHE_DIR``, else the user's cache)."""
    env = os.environ.get("OPTCAL_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "optcal" / "jit"


def compiler() -> str | None:
    """The C compiler's path (``CC``, else ``cc``, else ``gcc``), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name:
            path = shutil.which(name)
            if path:
                return path
    return None


class Compiled:
    """``fun`` compiled and evaluated once per row (see the module docstring).

    ``fun`` : the CasADi function (dense outputs); ``shared`` : indices of the inputs given
    once for all rows; ``library`` : the loaded shared object."""

    def __init__(self, fun: ca.Function, shared: Sequence[int], library: ctypes.CDLL):
        self.fun = fun
        self.shared = tuple(int(k) for k in shared)
        self._lib = library  # keeps the library loaded
        self._entry = getattr(library, ENTRY)
        self._entry.restype = ctypes.c_int
        self._entry.argtypes = [ctypes.c_longlong, ctypes.c_void_p, ctypes.c_void_p,
                                ctypes.c_void_p, ctypes.c_void_p]
        self._in_size = [fun.nnz_in(k) for k in range(fun.n_in())]
        self._out_size = [fun.nnz_out(k) for k in range(fun.n_out())]
        self._in = (ctypes.c_void_p * fun.n_in())()
        self._out = (ctypes.c_void_p * fun.n_out())()
        self._in_step = (ctypes.c_longlong * fun.n_in())(
            *[0 if k in self.shared else s for k, s in enumerate(self._in_size)])
        self._out_step = (ctypes.c_longlong * fun.n_out())(*self._out_size)
        self._keep: list[np.ndarray | None] = [None] * fun.n_in()  # the inputs last passed

    def __call__(self, *args, outputs: Sequence[int] | None = None) -> list[np.ndarray]:
        """Outputs (N, size) for inputs (N, size) (shared: (size,)). ``outputs``: only these
        outputs are written and returned (default all)."""
        n = None
        keep = self._keep
        for k, a in enumerate(args):
            if a is not keep[k]:  # (the same array as last time is already checked)
                a = np.ascontiguousarray(a, dtype=float)
                size = self._in_size[k]
                if k in self.shared:
                    if a.size != size:
                        raise ValueError(f"input {k} of {self.fun.name()}: {a.size} values, "
                                         f"expected {size}")
                elif a.size % max(size, 1) or (a.ndim > 1 and a.shape[-1] != size
                                               and size > 1):
                    raise ValueError(f"input {k} of {self.fun.name()}: shape {a.shape} for "
                                     f"rows of {size}")
                keep[k] = a
                self._in[k] = a.__array_interface__["data"][0]
            if k not in self.shared:
                rows = a.size // max(self._in_size[k], 1)
                if n is not None and rows != n:
                    raise ValueError(f"input {k} of {self.fun.name()}: {rows} rows, "
                                     f"expected {n}")
                n = rows
        if n is None:
            n = 1
        result = []
        out = self._out
        for k in range(len(self._out_size)):
            if outputs is None or k in outputs:
                o = np.empty((n, self._out_size[k]))
                out[k] = o.__array_interface__["data"][0]
                result.append(o)
            else:
                out[k] = None
        if self._entry(n, self._in, self._in_step, out, self._out_step):
            raise RuntimeError(f"the compiled {self.fun.name()} failed")
        return result


_LOADED: dict[str, ctypes.CDLL | None] = {}


def source_of(fun: ca.Function) -> str:
    """The C source: CasADi's code for ``fun`` and the row loop ``optcal_rows``."""
    gen = ca.CodeGenerator("optcal_rows.c", {"with_header": False})
    gen.add(fun)
    return gen.dump() + _DRIVER.format(
        name=fun.name(), entry=ENTRY, n_in=fun.n_in(), n_out=fun.n_out(),
        sz_arg=max(fun.sz_arg(), 1), sz_res=max(fun.sz_res(), 1), sz_iw=max(fun.sz_iw(), 1),
        sz_w=max(fun.sz_w(), 1))


_BY_FUNCTION: dict[tuple[int, tuple[int, ...]], tuple[ca.Function, Compiled | None]] = {}


def compiled_for(fun: ca.Function, shared: Sequence[int] = ()) -> Compiled | None:
    """``compiled(fun, shared)``, kept per function object (generating the C source takes
    a few milliseconds; callers keep their CasADi functions, so does this cache)."""
    if not enabled():
        return None
    key = (id(fun), tuple(shared))
    hit = _BY_FUNCTION.get(key)
    if hit is None or hit[0] is not fun:
        if len(_BY_FUNCTION) > 64:
            _BY_FUNCTION.clear()
        hit = (fun, compiled(fun, shared))
        _BY_FUNCTION[key] = hit
    return hit[1]


def compiled(fun: ca.Function, shared: Sequence[int] = ()) -> Compiled | None:
    """``fun`` compiled (from the disk cache when it was compiled before), or None when
    compilation is off (``OPTCAL_JIT=0``), no compiler is found or it fails (logged)."""
    if not enabled():
        return None
    for k in range(fun.n_out()):
        if not fun.sparsity_out(k).is_dense():
            raise ValueError(f"output {fun.name_out(k)} of {fun.name()} is sparse")
    source = source_of(fun)
    cc = compiler()
    key = cache_key(source, cc)
    if key not in _LOADED:
        _LOADED[key] = _load(fun.name(), source, cc, key)
    library = _LOADED[key]
    return None if library is None else Compiled(fun, shared, library)


def cache_key(source: str, cc: str | None) -> str:
    """The library's name in the cache: a hash of the C source, the compiler (path and
    version), the flags, CasADi's version and the machine's architecture, so that a library
    built by another compiler or for another machine is never loaded."""
    parts = [source, str(cc), compiler_version(cc), " ".join(FLAGS), ca.__version__,
             platform.machine(), platform.system()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


@functools.lru_cache(maxsize=4)
def compiler_version(cc: str | None) -> str:
    """The first line of ``cc --version`` ('' when there is no compiler or it fails)."""
    if cc is None:
        return ""
    try:
        done = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return ""
    return (done.stdout.splitlines() or [""])[0].strip()


def _load(name: str, source: str, cc: str | None, key: str) -> ctypes.CDLL | None:
    """Load the cached library, compiling it first when it is missing; a library that fails
    to load (truncated, from another system) is compiled again once, then loaded."""
    folder = cache_dir()
    target = folder / f"{name}_{key}.so"
    for attempt in range(2):
        if attempt == 1 or not target.exists():
            if cc is None:
                log.info("no C compiler found: %s runs in the CasADi virtual machine", name)
                return None
            try:
                _compile(source, cc, folder, target)
            except (OSError, subprocess.SubprocessError) as exc:
                log.warning("compiling %s failed (%s): it runs in the CasADi virtual machine",
                            name, exc)
                return None
        try:
            library = ctypes.CDLL(str(target))
            getattr(library, ENTRY)
            return library
        except (OSError, AttributeError) as exc:
            log.warning("loading %s failed (%s)%s", target, exc,
                        ": compiling it again" if attempt == 0 else
                        ": it runs in the CasADi virtual machine")
    return None


def _compile(source: str, cc: str, folder: Path, target: Path) -> None:
    """Compile ``source`` to ``target`` atomically (a temporary file in the same folder,
    then a rename: a concurrent process sees no partial library)."""
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as work:
        c_file = Path(work) / "source.c"
        c_file.write_text(source, encoding="utf-8")
        out = Path(work) / "library.so"
        done = subprocess.run([cc, *FLAGS, str(c_file), "-o", str(out), "-lm"],
                              capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise subprocess.SubprocessError(done.stderr.strip()[-500:] or "compiler error")
        os.replace(out, target)
