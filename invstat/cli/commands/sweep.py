"""``invstat sweep MODEL --grid KEY=START:STOP:STEP ... [--out FILE.csv|.parquet]``.

A dense grid (the Cartesian product of every ``--grid``) over plan keys or model parameters,
solved through the batch path (:mod:`invstat.batch`) chunk by chunk, so the grid is never held
in memory: each chunk of cases is generated, solved and appended to the output file.
"""

from __future__ import annotations

import argparse
import bz2
import contextlib
import gzip
import io
import lzma
import math
import sys
import time
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from invstat.batch.batch import default_chunk_size, iter_batches
from invstat.cli.app import (
    EXIT_CODES,
    add_option_argument,
    add_param_argument,
    add_plan_argument,
    add_pose_argument,
    add_width_argument,
    parse_assignments,
    parse_pose,
)
from invstat.errors import InputError, OptionError, PlanError
from invstat.io import atomic_path, compression_of
from invstat.model.model import load_model
from invstat.model.parameters import check_parameter_values
from invstat.output.console import make_console
from invstat.problem.compile import compile_problem
from invstat.problem.registry import make_criterion
from invstat.statics.equilibrium import equilibrium
from invstat.statics.plan import supported_plan_keys
from invstat.statics.pose import POSE_KEYS, validate_pose
from invstat.text import printable

HELP = "solve a dense grid of plans (or model parameters) in batch; write CSV or Parquet"

#: At most this many grid values per key (a typo such as step 1e-6 should not run for hours).
MAX_VALUES_PER_KEY = 10_000_000
#: At most this many cases in one sweep unless ``--max-cases`` allows more (1e8 cases of the
#: bundled model are about 25 GB of CSV).
MAX_CASES = 100_000_000
#: From this many cases on, the size, the estimated output and (after the first chunk) the
#: estimated time are printed to stderr before the run goes on.
LONG_RUN_CASES = 1_000_000
#: Rough bytes per number in the output, to estimate its size before it is written.
BYTES_PER_VALUE = {"csv": 20, "parquet": 8}


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="model file or bundled name (default, dynjaw, pachnicz2021)")
    p.add_argument("--grid", "-g", action="append", metavar="KEY=SPEC", default=[],
                   required=True,
                   help="a grid axis, repeatable (the grid is the product of all axes; the "
                        "first varies slowest). SPEC is START:STOP:STEP (STOP included when "
                        "on the step), a comma list v1,v2,... or one value. KEY is a plan key "
                        "(dtr mm; drot, yaw_right, ... deg), a pose key (open deg, glide mm, "
                        "gape mm) or a model parameter name")
    p.add_argument("--criterion", "-c", default="spring",
                   help="registered criterion (see `invstat criteria`); default: spring")
    add_plan_argument(p)
    add_pose_argument(p)
    add_param_argument(p, what="fixed model-parameter value for every case")
    add_option_argument(p)
    p.add_argument("--jacobian", "-j", metavar="KEYS", default=None,
                   help="also write dF/dKEY for these comma-separated plan keys or parameters "
                        "('all' = every plan key the model allows), as columns "
                        "d_MUSCLE_per_d_KEY (N per unit of KEY)")
    p.add_argument("--out", "-O", metavar="FILE", default=None,
                   help="write every case to FILE.csv or FILE.parquet ('-' = CSV on stdout; "
                        "FILE.csv.gz, .csv.bz2, .csv.xz or .csv.zip: compressed CSV); "
                        "without it a summary table is printed")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="Dask scheduler: 'local:N' (N worker processes here) or an address "
                        "such as tcp://host:8786; default: in-process")
    p.add_argument("--chunk-size", type=int, default=None, metavar="N",
                   help="cases per chunk (default 100000 for compiled criteria: closed forms "
                        "and the dual Newton solver; 4096 for the compiled LP solver; 200 "
                        "otherwise)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads per process for compiled criteria (default: all cores)")
    p.add_argument("--max-cases", type=int, default=MAX_CASES, metavar="N",
                   help=f"refuse grids of more than N cases (default {MAX_CASES:.0e}); the "
                        "size and the estimated output are printed before long runs")
    p.add_argument("--jit", dest="jit", action="store_true", default=None,
                   help="always JIT-compile compiled criteria (default: for large grids when a C "
                        "compiler is present)")
    p.add_argument("--no-jit", dest="jit", action="store_false",
                   help="never JIT-compile (use CasADi's virtual machine)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_width_argument(p)


def parse_grid_spec(item: str) -> tuple[str, np.ndarray]:
    """``"dtr=-10:10:0.1"`` -> ("dtr", array of 201 values); also ``a,b,c`` and one value.

    Raises
    ------
    PlanError
        For a malformed item, a zero/negative-count range or too many values.
    """
    key, sep, spec = item.partition("=")
    key, spec = key.strip(), spec.strip()
    if not sep or not key or not spec:
        raise PlanError(f"--grid takes KEY=START:STOP:STEP, KEY=v1,v2,... or KEY=VALUE; got "
                        f"{item!r}")
    try:
        parts = [float(x) for x in spec.split(":" if ":" in spec else ",")]
    except ValueError:
        parts = []
    if not parts or (":" in spec and len(parts) != 3):
        raise PlanError(f"--grid {key}: cannot read {spec!r} as START:STOP:STEP or a comma "
                        "list of numbers")
    if ":" in spec:
        start, stop, step = parts
        if not all(math.isfinite(v) for v in parts) or step == 0:
            raise PlanError(f"--grid {key}: STEP must be a non-zero finite number and "
                            f"START, STOP finite; got {spec!r}")
        count = (stop - start) / step
        if not math.isfinite(count) or count + 1 > MAX_VALUES_PER_KEY:
            raise PlanError(f"--grid {key}: START:STOP:STEP {spec!r} gives more than "
                            f"{MAX_VALUES_PER_KEY} values; use a larger STEP")
        if count < -1e-9:
            raise PlanError(f"--grid {key}: STEP {step:g} goes away from STOP {stop:g} "
                            f"(START {start:g}); flip its sign")
        n = math.floor(count + 1e-9) + 1
        if n > MAX_VALUES_PER_KEY:
            raise PlanError(f"--grid {key}: {n} values is more than {MAX_VALUES_PER_KEY}; "
                            "use a larger STEP")
        values = start + step * np.arange(n)
        # clean decimals (0.1 * 3 -> 0.3, not 0.30000000000000004), 12 significant digits
        big = max(abs(start), abs(stop), abs(step))
        values = np.round(values, max(0, 12 - math.floor(math.log10(big)))
                          if big > 0 else 12)
    else:
        values = np.array(parts)
    if not np.isfinite(values).all():
        raise PlanError(f"--grid {key}: every value must be finite, got {spec!r}")
    return key, values


class Grid:
    """The Cartesian product of axes, generated lazily in chunks (first axis slowest)."""

    def __init__(self, axes: list[tuple[str, np.ndarray]]):
        names = [k for k, _ in axes]
        dup = sorted({k for k in names if names.count(k) > 1})
        if dup:
            raise PlanError(f"--grid given more than once for {', '.join(dup)}")
        self.keys = tuple(names)
        self.values = [v for _, v in axes]
        self.shape = tuple(len(v) for v in self.values)
        self.size = math.prod(self.shape)  # a Python int: never overflows

    def describe(self) -> str:
        """``"201 x 3 = 603 cases (dtr x drot)"``."""
        return (f"{' x '.join(map(str, self.shape))} = {self.size:,} cases "
                f"({' x '.join(self.keys)})")

    def chunks(self, size: int):
        for start in range(0, self.size, size):
            flat = np.arange(start, min(start + size, self.size), dtype=np.int64)
            idx = np.unravel_index(flat, self.shape)
            yield np.column_stack([v[i] for v, i in zip(self.values, idx, strict=True)])

    def check(self, base: Mapping[str, float]) -> None:
        """Each axis's values against the model file's rules for its parameter
        (:func:`invstat.model.parameters.check_parameter_values`), before anything runs.

        Raises
        ------
        PlanError
            Naming the axis and its first bad value.
        """
        for key, values in zip(self.keys, self.values, strict=True):
            try:
                check_parameter_values([key], values[:, None], base, rows=None,
                                       directions=False)
            except PlanError as exc:
                raise PlanError(f"--grid {key}: {exc}") from None

    def checked_chunks(self, size: int, base: Mapping[str, float]) -> Iterator[np.ndarray]:
        """:meth:`chunks`, each checked as a whole (axes that combine into one load
        direction can make it zero only together)."""
        done = 0
        for X in self.chunks(size):
            check_parameter_values(self.keys, X, base, rows="grid case", offset=done)
            done += X.shape[0]
            yield X


class _Writer:
    """Streams chunks of the case table to CSV (or stdout) or Parquet, atomically; CSV is
    compressed by the file name's suffix (``.gz``, ``.bz2``, ``.xz``, ``.zip``)."""

    def __init__(self, path: str):
        self.path = path
        self.compression = None if path == "-" else compression_of(path)
        low = path.lower()
        stem = low[:-len(Path(low).suffix)] if self.compression else low
        self.kind = "parquet" if stem.endswith((".parquet", ".pq")) else "csv"
        if self.kind == "parquet" and self.compression:
            raise InputError(f"--out {path}: Parquet files are compressed inside; drop the "
                             f"{Path(path).suffix} suffix")
        if path != "-" and self.kind == "csv" and not stem.endswith(".csv"):
            raise InputError(f"--out {path}: use a .csv (.csv.gz, .csv.bz2, .csv.xz, .csv.zip) "
                             "or .parquet file name (or '-' for CSV on stdout)")
        if self.compression == "zstd":
            raise InputError(f"--out {path}: .zst is not supported; use .csv.gz, .csv.bz2, "
                             ".csv.xz or .csv.zip")
        self._ctx: contextlib.AbstractContextManager[Path] | None = None
        self._fh: TextIO | None = None
        self._stack = contextlib.ExitStack()
        self._pq: Any = None  # pyarrow.parquet.ParquetWriter
        self._tmp = Path()
        self._wrote = False

    def __enter__(self):
        if self.path == "-":
            self._fh = sys.stdout
            return self
        self._ctx = atomic_path(self.path)
        self._tmp = self._ctx.__enter__()
        try:
            if self.kind == "csv":
                self._fh = self._stack.enter_context(_open_text(self._tmp, self.compression,
                                                                Path(self.path).stem))
        except BaseException:
            self._ctx.__exit__(*sys.exc_info())
            raise
        return self

    def size(self) -> int:
        """Bytes written to the output so far (0 for stdout)."""
        if self._ctx is None:
            return 0
        if self._fh is not None:
            self._fh.flush()
        try:
            return self._tmp.stat().st_size
        except OSError:
            return 0

    def write(self, df) -> None:
        if self.kind == "csv":
            df.to_csv(self._fh, header=not self._wrote, index=False)
            self._wrote = True
            return
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise InputError("--out *.parquet needs pyarrow: pip install 'invstat[parquet]' "
                             "(or write .csv)") from None
        table = pa.Table.from_pandas(df, preserve_index=False)
        if self._pq is None:
            self._pq = pq.ParquetWriter(self._tmp, table.schema)
        self._pq.write_table(table)

    def __exit__(self, exc_type, exc, tb):
        try:
            if self._pq is not None:
                self._pq.close()
            self._stack.close()
        except BaseException:
            if self._ctx is not None:
                self._ctx.__exit__(*sys.exc_info())
            raise
        if self._ctx is not None:
            return self._ctx.__exit__(exc_type, exc, tb)
        return False


@contextlib.contextmanager
def _zipped_text(path, member: str) -> Iterator[TextIO]:
    """A text handle writing one member ``member`` of a new zip file ``path``."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf, \
            zf.open(member, "w", force_zip64=True) as raw, \
            io.TextIOWrapper(raw, encoding="utf-8", newline="") as fh:
        yield fh


def _open_text(path, compression: str | None, member: str):
    """A text handle writing ``path`` (UTF-8, ``newline=""``), compressed as asked."""
    if compression is None:
        return open(path, "w", newline="", encoding="utf-8")
    if compression == "zip":
        return _zipped_text(path, member)
    opener: Any = {"gzip": gzip.open, "bz2": bz2.open, "xz": lzma.open}[compression]
    return opener(path, "wt", newline="", encoding="utf-8")


def jacobian_column(muscle: str, key: str) -> str:
    """Name of the output column of ``dF_muscle / d key`` (no slash, so every tool reads it):
    ``d_superficial_masseter_right_per_d_dtr``."""
    return f"d_{muscle}_per_d_{key}"


def _frame(keys, cases, muscles, out, wrt):
    import pandas as pd

    cols = {k: cases[:, j] for j, k in enumerate(keys)}
    F = out["forces"]
    for j, m in enumerate(muscles):
        cols[m] = F[:, j]
    if wrt:
        J = out["jacobian"]
        for j, m in enumerate(muscles):
            for i, w in enumerate(wrt):
                cols[jacobian_column(m, w)] = J[:, j, i]
    cols["status"] = out["status"]
    cols["residual"] = out["residual"]
    cols["nonunique"] = out["nonunique"]
    return pd.DataFrame(cols)


def run(args) -> int:
    plan = parse_assignments(args.plan, "plan", numeric=True)
    pose = parse_pose(args)
    params = parse_assignments(args.param, "param", numeric=True)
    options = parse_assignments(args.option, "option")
    for flag, value in (("--threads", args.threads), ("--chunk-size", args.chunk_size),
                        ("--max-cases", args.max_cases)):
        if value is not None and value < 1:
            raise OptionError(f"{flag} must be a positive integer, got {value}")
    grid = Grid([parse_grid_spec(g) for g in args.grid])
    if grid.size > args.max_cases:
        raise OptionError(f"the grid has {grid.describe()}, more than the limit of "
                          f"{args.max_cases:,} (--max-cases); use fewer values per axis, or "
                          f"raise --max-cases if you mean it (the output would be about "
                          f"{_human_bytes(_estimate_bytes(grid, args))})")
    model = load_model(args.model)
    wrt = None
    if args.jacobian:
        wrt = (supported_plan_keys(model) if args.jacobian.strip() == "all"
               else tuple(w.strip() for w in args.jacobian.split(",") if w.strip()))
    for k in grid.keys:
        if k in plan or k in params or k in pose:
            raise PlanError(f"{k!r} is both a --grid axis and a fixed --plan/--pose/--param "
                            "value")

    crit = make_criterion(args.criterion, **options)
    eq = equilibrium(model)
    for k in grid.keys:
        eq.index(k)  # unknown names: the one message that lists what exists
    # pose axes: a key the model can apply, values the pose allows (e.g. 0 <= gape <= max)
    eq.validate_params([k for k in grid.keys if k in POSE_KEYS])
    for k, values in zip(grid.keys, grid.values, strict=True):
        if k in POSE_KEYS:
            for v in (float(np.min(values)), float(np.max(values))):
                validate_pose({**pose, k: v}, model)
    base = dict(zip(eq.p_names, eq.parameter_vector(plan, params, pose), strict=True))
    grid.check(base)
    size = args.chunk_size or default_chunk_size(compile_problem(crit, eq))
    muscles = tuple(model.muscles)
    counts: dict[str, int] = {}
    stats: dict[str, Any] = {"min": np.full(len(muscles), np.inf),
                             "max": np.full(len(muscles), -np.inf),
             "sum": np.zeros(len(muscles)), "n": 0}

    console = Console(stderr=True)
    progress = Progress(TextColumn("[bold]sweep[/] {task.description}"), BarColumn(),
                        MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                        console=console, transient=True,
                        disable=args.no_progress or not console.is_terminal)
    writer = _Writer(args.out) if args.out else None
    n_values = len(grid.keys) + len(muscles) * (1 + len(wrt or ())) + 3
    long_run = grid.size >= LONG_RUN_CASES
    if long_run:
        note = (f"; output about {_human_bytes(_estimate_bytes(grid, args, n_values))}"
                + (" before compression" if writer and writer.compression else "")
                if args.out and args.out != "-" else "")
        sys.stderr.write(f"invstat: sweep of {grid.describe()}{note}; the time is estimated "
                         "after the first chunk\n")
    t_start = time.perf_counter()
    with progress, (writer if writer is not None else contextlib.nullcontext()):
        task = progress.add_task(escape(printable(f"{crit.name} on {model.name or args.model}")),
                                 total=grid.size)
        gen = iter_batches(model, crit, keys=grid.keys, chunks=grid.checked_chunks(size, base),
                           n_cases=grid.size, plan=plan, params=params, pose=pose, wrt=wrt,
                           chunk_size=size, jit=args.jit, threads=args.threads,
                           scheduler=args.scheduler,
                           progress=lambda done: progress.update(task, completed=done))
        first_rejected = None
        for _, out in gen:
            if out.get("rejected") and first_rejected is None:
                i = min(out["rejected"])
                first_rejected = (", ".join(f"{k}={v:g}" for k, v in
                                            zip(grid.keys, out["cases"][i], strict=True)),
                                  out["rejected"][i])
            for s, c in zip(*np.unique(out["status"].astype(str), return_counts=True),
                            strict=True):
                counts[str(s)] = counts.get(str(s), 0) + int(c)
            F = out["forces"]
            ok = np.isfinite(F).all(axis=1)
            if ok.any():
                stats["min"] = np.minimum(stats["min"], F[ok].min(axis=0))
                stats["max"] = np.maximum(stats["max"], F[ok].max(axis=0))
                stats["sum"] += F[ok].sum(axis=0)
                stats["n"] += int(ok.sum())
            if writer is not None:
                writer.write(_frame(grid.keys, out["cases"], muscles, out, wrt))
            if long_run:
                long_run = False
                _report_estimate(len(out["forces"]), grid.size, time.perf_counter() - t_start,
                                 writer.size() if writer is not None else 0)

    if args.out != "-":
        _print_summary(grid, muscles, stats, counts, args, crit.name, model)
    # plan_error (2) and mechanism (3): cases the geometry-and-mechanism check rejects
    worst = max((EXIT_CODES[s] for s in counts), default=0)
    if worst:
        summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        sys.stderr.write(f"invstat: not every case is optimal: {summary}\n")
        if first_rejected:
            n_rejected = counts.get("plan_error", 0) + counts.get("mechanism", 0)
            sys.stderr.write(f"invstat: {n_rejected} case(s) rejected, the "
                             f"first ({first_rejected[0]}): {first_rejected[1]}\n")
    return worst


def _print_summary(grid, muscles, stats, counts, args, crit_name, model) -> None:
    axes = ", ".join(f"{k} {v[0]:g}..{v[-1]:g} ({len(v)})" for k, v in
                     zip(grid.keys, grid.values, strict=True))
    name = escape(printable(model.name or args.model))  # the title is rich markup
    table = Table(title=f"{escape(crit_name)} sweep of {name}: {grid.size} cases over {axes}")
    table.add_column("muscle")
    for c in ("min N", "mean N", "max N"):
        table.add_column(c, justify="right")
    n = max(stats["n"], 1)
    for j, m in enumerate(muscles):
        table.add_row(m, f"{stats['min'][j]:.2f}", f"{stats['sum'][j] / n:.2f}",
                      f"{stats['max'][j]:.2f}")
    console = make_console(args.width)
    console.print(table, markup=False)
    console.print("status: " + ", ".join(f"{s} {c}" for s, c in sorted(counts.items())),
                  markup=False, highlight=False)
    if args.out:
        console.print(f"wrote {grid.size} rows to {printable(args.out)}", markup=False,
                      highlight=False)


def _estimate_bytes(grid: Grid, args, n_values: int | None = None) -> int:
    """Rough size of the output before compression (bytes), from the number of columns."""
    if n_values is None:
        n_values = len(grid.keys) + 30  # muscles not known yet: a typical model
    kind = "parquet" if str(args.out or "").lower().endswith((".parquet", ".pq")) else "csv"
    return grid.size * n_values * BYTES_PER_VALUE[kind]


def _human_bytes(n: float) -> str:
    for unit in ("bytes", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"  # pragma: no cover


def _human_time(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 172800:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


def _report_estimate(done: int, total: int, elapsed: float, written: int) -> None:
    """After the first chunk of a long sweep: the estimated total time (and output size)."""
    if done <= 0 or done >= total:
        return
    scale = total / done
    size = f", output about {_human_bytes(written * scale)}" if written else ""
    sys.stderr.write(f"invstat: sweep: {done:,} of {total:,} cases in {elapsed:.1f} s; "
                     f"estimated total {_human_time(elapsed * scale)}{size}\n")
