"""CasADi functions compiled once and evaluated over many cases: JIT, map, buffers.

:class:`MappedFunction` turns SX outputs of one input vector ``x`` into a function evaluated
for a whole table of cases in few calls: JIT-compiled with the system C compiler where one is
found (CasADi's ``shell`` compiler, flags :data:`JIT_FLAGS`; otherwise, or if compiling fails,
with an :class:`~invstat.errors.InvstatWarning`, CasADi's SX virtual machine: the same numbers,
slower), mapped with threads over blocks of :data:`MAP_BLOCK` cases (CasADi builds a map in
time proportional to its size, so one block size is built once; the last block is padded) and
fed through CasADi's buffer interface (numpy memory in and out). JIT sources and libraries go
to a private temporary folder removed at exit. The compiled closed forms use it; compiled
solvers of other criteria plug in the same way.
"""

from __future__ import annotations

import atexit
import gc
import os
import shutil
import tempfile
import threading
import warnings
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from invstat.errors import InvstatWarning

__all__ = ["JIT_FLAGS", "MAP_BLOCK", "MappedFunction", "case_inputs", "find_compiler",
           "fold_unvaried", "on_exit"]

#: Cases per call of a mapped function (CasADi builds a map in time proportional to its size,
#: so one block size is built once and reused).
MAP_BLOCK = 8192
#: Flags given to the C compiler for JIT.
JIT_FLAGS = ("-O3", "-march=native")


def find_compiler() -> str | None:
    """The C compiler used for JIT (``$CC``, else gcc, cc or clang on the PATH), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if name and shutil.which(name):
            return name
    return None


_JIT_DIR: list[str] = []
_CLEANUPS: list[Callable[[], None]] = []


def on_exit(callback: Callable[[], None]) -> None:
    """Call ``callback`` (e.g. a cache clear, so compiled functions remove their own files)
    before the JIT folder is removed at exit."""
    _CLEANUPS.append(callback)


def _jit_directory() -> str:
    """A private temporary folder for JIT sources and libraries (removed at exit), so nothing
    is left in the working directory."""
    if not _JIT_DIR:
        # a Dask worker started by scheduler="local:N" builds inside the cluster's own scratch
        # folder, which the main process removes (workers may not run their exit handlers)
        root = os.environ.get("INVSTAT_SCRATCH")
        path = tempfile.mkdtemp(prefix="invstat-jit-",
                                dir=root if root and os.path.isdir(root) else None)
        atexit.register(_remove_jit_directory, path)
        _JIT_DIR.append(path)
    return _JIT_DIR[0]


def _remove_jit_directory(path: str) -> None:
    for callback in _CLEANUPS:
        callback()
    gc.collect()
    shutil.rmtree(path, ignore_errors=True)


def case_inputs(eq, names: tuple[str, ...], base: np.ndarray, wrt: tuple[str, ...]):
    """The input of a kernel specialised to a chunk: ``(x, pe, inputs)``.

    ``inputs`` are the varied ``names`` then the ``wrt`` names that are not varied, ``x`` the
    (len(inputs),) SX of their values and ``pe`` the parameter vector with every other entry
    folded to its ``base`` value (a constant)."""
    inputs = tuple(dict.fromkeys(tuple(names) + tuple(wrt)))
    pos = {eq.index(nm): j for j, nm in enumerate(inputs)}
    x = ca.SX.sym("x", len(inputs))
    pe = ca.vertcat(*[x[pos[i]] if i in pos else ca.SX(float(base[i]))
                      for i in range(base.size)])
    return x, pe, inputs


def fold_unvaried(eq, outs: list, x, names: tuple[str, ...], inputs: tuple[str, ...],
                  base: np.ndarray):
    """``(outs, x)`` with the ``wrt`` inputs that are not varied (after ``names`` in
    ``inputs``) folded to their base values, once the outputs are differentiated (13,000 ->
    1,000 operations for all 8 plan keys on a 2-key grid)."""
    extra = inputs[len(names):]
    if not extra:
        return outs, x
    xv = ca.SX.sym("xv", len(names))
    repl = ca.vertcat(xv, ca.DM([float(base[eq.index(nm)]) for nm in extra]))
    return ca.substitute(outs, [x], [repl]), xv


class MappedFunction:
    """``x -> outs`` (SX) compiled once, evaluated for ``(c, len(x))`` tables of cases.

    Parameters
    ----------
    label : str
        Name of the function (and of its JIT library).
    x : (m,) SX
        The one input.
    outs : list of SX
        Outputs (column vectors or matrices; each is returned flattened per case).
    jit : bool
        JIT-compile with the C compiler if one is found.

    Attributes
    ----------
    jit : bool
        Whether the function is JIT-compiled (False: CasADi's virtual machine).
    n_instructions : int
        Size of the function (CasADi instructions).
    sizes : tuple of int
        Entries of each output per case.
    """

    def __init__(self, label: str, x, outs: list, jit: bool):
        # dense outputs: the buffer interface writes only an output's structural nonzeros (a
        # derivative that is structurally zero would leave its memory unwritten)
        outs = [ca.densify(o) for o in outs]
        if hasattr(ca, "cse"):
            outs = ca.cse(outs)
        self.sizes = tuple(int(o.numel()) for o in outs)
        self.jit = False
        self.n_instructions = ca.Function("f", [x], outs).n_instructions()
        compiler = find_compiler() if jit else None
        if jit and compiler is None:
            warnings.warn("no C compiler found (set $CC or install gcc): batch solves use "
                          "CasADi's virtual machine instead of JIT (same numbers, slower)",
                          InvstatWarning, stacklevel=5)
        if compiler is not None:
            opts: dict[str, Any] = {
                "jit": True, "compiler": "shell", "jit_cleanup": True, "jit_name": label,
                "jit_options": {"compiler": compiler, "flags": list(JIT_FLAGS),
                                "verbose": False, "directory": _jit_directory() + os.sep}}
            try:
                self.f = ca.Function(label, [x], outs, opts)
                self.jit = True
            except RuntimeError as exc:  # compiler present but failing: fall back
                why = " ".join(str(exc).split())[:200]
                warnings.warn(f"JIT compilation with {compiler!r} failed; batch solves use "
                              f"CasADi's virtual machine instead ({why})",
                              InvstatWarning, stacklevel=5)
        if not self.jit:
            self.f = ca.Function(label, [x], outs)
        self._maps: dict[tuple[int, int], Any] = {}
        self._lock = threading.Lock()

    def _mapped(self, size: int, threads: int):
        key = (size, threads)
        with self._lock:
            fm = self._maps.get(key)
            if fm is None:
                fm = (self.f.map(size, "thread", threads) if threads > 1 else self.f.map(size))
                if len(self._maps) > 8:
                    self._maps.clear()
                self._maps[key] = fm
        return fm

    def __call__(self, X: np.ndarray, threads: int = 1) -> list[np.ndarray]:
        """Evaluate every row of ``X`` ((c, m) float): ``[(c, sizes[k]) float, ...]``, blocks
        of :data:`MAP_BLOCK` cases, each one call of the mapped function."""
        c = X.shape[0]
        # CasADi's buffer interface: numpy memory in and out, no DM copies. Row-major (c, m)
        # numpy is column-major (m, c), the layout of the mapped function.
        Xc = np.ascontiguousarray(X, dtype=float)
        outs = [np.empty((c, d)) for d in self.sizes]
        if c == 0:
            return outs
        size = min(c, MAP_BLOCK)
        fm = self._mapped(size, threads)
        buf, evaluate = fm.buffer()
        for start in range(0, c, size):
            stop = min(start + size, c)
            if stop - start == size:
                xin, targets = Xc[start:stop], [a[start:stop] for a in outs]
            else:  # pad the tail with copies of its first case
                xin = np.empty((size, Xc.shape[1]))
                xin[:stop - start] = Xc[start:stop]
                xin[stop - start:] = Xc[start]
                targets = [np.empty((size, *a.shape[1:])) for a in outs]
            buf.set_arg(0, np.ascontiguousarray(xin).data)
            for j, arr in enumerate(targets):
                buf.set_res(j, arr.data)
            evaluate()
            if stop - start != size:
                for a, t in zip(outs, targets, strict=True):
                    a[start:stop] = t[:stop - start]
        return outs
