"""The paper's BSSO study: one-at-a-time displacements, Table 3, superposition, criteria.

Pachnicz & Strozyk (2021) moved the segments of a bilateral sagittal split osteotomy one at a
time (the *sweep*: 80 single displacements plus the preoperative state 0) and reported the
percentage change of every elevator force against state 0 (their Table 3). For combinations of
displacements they estimated the forces as state 0 plus the sum of the single-displacement
differences and compared with the full solve (max 1.2% error, mostly >99.9% accuracy).

Public pieces::

    single_displacements()          # the 81 plans of the sweep (DataFrame)
    planned_combinations()          # 5 documented "planned" combinations
    random_combinations(n, seed)    # n random combinations in the paper's ranges
    seeded_combinations(seed)       # the 10 combinations of the study (5 planned + 5 random)
    run_bsso(model, criterion)      # -> BSSOStudy (Table 3, superposition, CSV/PNG writer)
    compare_criteria(model)         # the sweep under every registered criterion

Every plan is a row of a ``pandas.DataFrame`` whose columns are plan keys (mm, degrees); all
solves go through one private function, :func:`_solve_plans`, so the way a batch is computed
never changes the study's results.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from invstat import tolerances as tol
from invstat.api import solve
from invstat.arrays import product_index
from invstat.batch.batch import jacobian_batch, solve_batch
from invstat.batch.condylar import CONDYLAR_FIELDS
from invstat.condylar import QUANTITIES
from invstat.errors import InvstatError, OptionError, PlanError
from invstat.io import output_folder, write_text_atomic, write_with
from invstat.model.model import Model, load_model
from invstat.output.figures import plot_comparison, plot_superposition, plot_sweep
from invstat.problem import registry
from invstat.statics.plan import (
    PLAN_KEYS,
    supported_plan_keys,
    unsupported_plan_keys,
    validate_plan,
)
from invstat.status import SOLVED, has_solution
from invstat.studies.uncertainty import MIN_SAMPLES, Z975, resolve_inputs, sample_inputs
from invstat.text import for_figure, printable

__all__ = [
    "ABBREVIATIONS",
    "PAPER_RANGES",
    "PAPER_TABLE3_FILES",
    "PROXIMAL_KEYS",
    "SWEEP_GRID",
    "BSSOStudy",
    "CriterionComparison",
    "compare_criteria",
    "muscle_columns",
    "paper_table3",
    "percent_change",
    "planned_combinations",
    "random_combinations",
    "run_bsso",
    "seeded_combinations",
    "single_displacements",
    "superposition_estimate",
    "sweep_keys",
    "table3_uncertainty",
]

#: Proximal-segment rotation keys, in the order of :data:`invstat.PLAN_KEYS`.
PROXIMAL_KEYS: tuple[str, ...] = PLAN_KEYS[2:]
#: The paper's one-at-a-time grid: dtr -10..10 mm step 2, every rotation -5..5 deg step 1.
SWEEP_GRID: dict[str, np.ndarray] = {
    "dtr": np.arange(-10.0, 10.0 + 1e-9, 2.0),
    **{k: np.arange(-5.0, 5.0 + 1e-9, 1.0) for k in PLAN_KEYS[1:]},
}
#: The paper's ranges of every plan key (mm, degrees): random combinations are drawn in them.
PAPER_RANGES: dict[str, tuple[float, float]] = {k: (float(v[0]), float(v[-1]))
                                                for k, v in SWEEP_GRID.items()}
#: Muscle name without its side suffix -> the paper's abbreviation (Table 3 columns).
ABBREVIATIONS: dict[str, str] = {
    "superficial_masseter": "SM",
    "deep_masseter": "DM",
    "medial_pterygoid": "MP",
    "anterior_temporalis": "AT",
    "middle_temporalis": "MT",
    "posterior_temporalis": "PT",
}
#: The paper's abbreviation -> the muscle's name in words (figure legends).
MUSCLE_NAMES: dict[str, str] = {v: k.replace("_", " ") for k, v in ABBREVIATIONS.items()}
#: The paper's criterion for agreement of the superposition estimate: max error 1.2%.
PAPER_MAX_ERROR_PCT = 1.2
#: At most this many random combinations in one study (each is a full solve; the plan table
#: alone takes 64 bytes per combination).
MAX_RANDOM_COMBINATIONS = 1_000_000
_ROLE_SUFFIX = {"working": "w", "balancing": "b"}


# -- plans ----------------------------------------------------------------------------------
def sweep_keys(model: Model) -> tuple[list[str], dict[str, str]]:
    """Plan keys the model can be swept over, and the reason for every key it cannot.

    A key needs the segment it moves (``PLAN_SEGMENTS``) and, for rotations, that segment's
    pivot.

    Returns
    -------
    keys : list of str
    skipped : dict of str to str
    """
    return (list(supported_plan_keys(model)),
            {k: why.reason for k, why in unsupported_plan_keys(model).items()})


def _plan_frame(rows: Sequence[Mapping[str, float]], index) -> pd.DataFrame:
    df = pd.DataFrame([validate_plan(r) for r in rows], index=index, columns=list(PLAN_KEYS))
    return df.astype(float)


def single_displacements(keys: Sequence[str] = PLAN_KEYS,
                         grid: Mapping[str, Sequence[float]] | None = None) -> pd.DataFrame:
    """The one-at-a-time plans: state 0, then every non-zero grid value of every key.

    Parameters
    ----------
    keys : sequence of str, default every plan key
    grid : mapping of key to values, default :data:`SWEEP_GRID`

    Returns
    -------
    DataFrame
        Index ``case`` (``"S0"``, ``"dtr=-10"``, ...); columns ``parameter``, ``value`` and
        every plan key (mm, degrees). For the default arguments: 81 rows (the paper's 80
        single displacements plus the preoperative state).
    """
    grid_: dict[str, Sequence[float]] = {k: list(v) for k, v in
                                         (SWEEP_GRID if grid is None else grid).items()}
    rows: list[dict[str, float]] = [{}]
    names, params, values = ["S0"], ["S0"], [0.0]
    for key in keys:
        if key not in PLAN_KEYS:
            validate_plan({key: 0.0})  # raises with the list of valid keys
        for v in grid_[key]:
            v = float(v)
            if v == 0.0:
                continue
            rows.append({key: v})
            names.append(f"{key}={v:+g}")
            params.append(key)
            values.append(v)
    df = _plan_frame(rows, pd.Index(names, name="case"))
    df.insert(0, "value", values)
    df.insert(0, "parameter", params)
    return df


#: The 5 "planned" combinations: an advancement or a setback of the distal segment with small
#: rotations of the kind that go with it (grid values, so the estimate needs no interpolation).
_PLANNED = {
    # advancement, counterclockwise distal rotation, proximal segments flared out and tipped
    "P1": {"dtr": 6, "drot": 2, "yaw_right": 2, "pitch_right": -1, "roll_right": 1,
           "yaw_left": 2, "pitch_left": -1, "roll_left": 1},
    # large advancement, slight clockwise rotation, asymmetric flaring (condylar sag)
    "P2": {"dtr": 8, "drot": -1, "yaw_right": 3, "pitch_right": -2, "roll_right": 1,
           "yaw_left": 2, "pitch_left": -2, "roll_left": 0},
    # small advancement with counterclockwise rotation, proximal segments rolled in
    "P3": {"dtr": 4, "drot": 3, "yaw_right": 1, "pitch_right": 1, "roll_right": -1,
           "yaw_left": 1, "pitch_left": 0, "roll_left": -1},
    # setback, clockwise rotation, proximal segments turned in (overlap at the split)
    "P4": {"dtr": -6, "drot": -2, "yaw_right": -2, "pitch_right": 1, "roll_right": -1,
           "yaw_left": -2, "pitch_left": 1, "roll_left": -1},
    # small setback, counterclockwise rotation, counterclockwise pitch (the paper's levelling
    # example: counterclockwise pitch in setback)
    "P5": {"dtr": -4, "drot": 1, "yaw_right": -1, "pitch_right": 2, "roll_right": 0,
           "yaw_left": -2, "pitch_left": 1, "roll_left": 1},
}


def planned_combinations() -> pd.DataFrame:
    """Five documented "planned" combinations (advancement or setback with small compatible
    rotations), all on grid values of :data:`SWEEP_GRID`.

    The paper's own five (its Supplementary Table 4) are not part of the published text; these
    are chosen in the same spirit: P1-P3 advance the distal segment (4-8 mm), P4-P5 set it back
    (4-6 mm), with distal rotations of 1-3 deg and proximal rotations of 0-3 deg.

    Returns
    -------
    DataFrame
        Index ``P1`` .. ``P5``; one column per plan key (mm, degrees).
    """
    return _plan_frame(list(_PLANNED.values()), pd.Index(list(_PLANNED), name="case"))


def random_combinations(n: int, seed: int = 2021,
                        ranges: Mapping[str, tuple[float, float]] | None = None,
                        keys: Sequence[str] = PLAN_KEYS, prefix: str = "R") -> pd.DataFrame:
    """``n`` combinations with every key drawn uniformly in the paper's ranges.

    Parameters
    ----------
    n : int
    seed : int, default 2021
        Seed of ``numpy.random.default_rng``: the same seed gives the same plans.
    ranges : mapping of key to (low, high), default :data:`PAPER_RANGES`
    keys : sequence of str
        Keys to draw; the others stay 0.
    prefix : str
        Case names are ``prefix1`` .. ``prefixn``.

    Returns
    -------
    DataFrame
        ``n`` rows, one column per plan key (mm, degrees).
    """
    _check_study_arguments(n, seed)
    ranges = dict(PAPER_RANGES if ranges is None else ranges)
    rng = np.random.default_rng(seed)
    data = np.zeros((n, len(PLAN_KEYS)))
    for j, key in enumerate(PLAN_KEYS):  # draw every key, so `keys` does not reseed others
        lo, hi = ranges.get(key, PAPER_RANGES[key])
        col = rng.uniform(lo, hi, n)
        if key in keys:
            data[:, j] = col
    return pd.DataFrame(data, index=pd.Index([f"{prefix}{i + 1}" for i in range(n)],
                                             name="case"), columns=list(PLAN_KEYS))


def _check_study_arguments(n_random, seed, interpolation: str = "cubic") -> None:
    """OptionError unless ``0 <= n_random <= MAX_RANDOM_COMBINATIONS``, ``seed`` is an
    integer >= 0 and ``interpolation`` is ``"cubic"`` or ``"linear"``."""
    for what, v, hi in (("the number of random combinations (n_random, --n-random)", n_random,
                         MAX_RANDOM_COMBINATIONS), ("the seed (seed, --seed)", seed, None)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0 or (
                hi is not None and v > hi):
            limit = f" from 0 to {hi:,}" if hi is not None else " >= 0"
            raise OptionError(f"{what} must be a whole number{limit}, got {v!r}")
    if interpolation not in ("cubic", "linear"):
        raise OptionError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")


def seeded_combinations(seed: int = 2021, keys: Sequence[str] = PLAN_KEYS) -> pd.DataFrame:
    """The study's 10 combinations: :func:`planned_combinations` and 5 random ones.

    Returns
    -------
    DataFrame
        Index ``P1..P5, R1..R5``; column ``kind`` ("planned"/"random") and every plan key.
    """
    planned = planned_combinations()
    planned[[k for k in PLAN_KEYS if k not in keys]] = 0.0
    rnd = random_combinations(5, seed, keys=keys)
    df = pd.concat([planned, rnd])
    df.insert(0, "kind", ["planned"] * len(planned) + ["random"] * len(rnd))
    return df


# -- solving --------------------------------------------------------------------------------
@dataclasses.dataclass
class _Notes:
    """Cases that did not solve cleanly (row label -> status and message)."""

    items: list[str] = dataclasses.field(default_factory=list)


def _solve_plans(model: Model, criterion, plans: pd.DataFrame, *,
                 options: Mapping[str, Any] | None = None,
                 params: Mapping[str, float] | None = None,
                 advance: Callable[[int], None] | None = None,
                 notes: _Notes | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Muscle forces and condylar loads for every plan (row) of ``plans``: the study's one
    solving function.

    Parameters
    ----------
    model : Model
    criterion : str or Criterion
    plans : DataFrame
        Columns that are plan keys are used; other columns are ignored.
    options : mapping, optional
        Criterion options.
    params : mapping, optional
        Model-parameter overrides for every plan (as ``params`` of :func:`invstat.solve`).
    advance : callable, optional
        Called with 1 after every solve (progress bar).
    notes : _Notes, optional
        Receives a line for every case that failed or was flagged inaccurate.

    Returns
    -------
    forces : (N, n_muscles) float, N
        Muscle forces in ``model.muscles`` order; a row of NaN where the solve failed.
    loads : (N, n_supports, 3) float
        :data:`invstat.condylar.QUANTITIES` (compressive N, magnitude N, angle deg) of every
        support, in model order; NaN where the solve failed.
    """
    cols = [k for k in plans.columns if k in PLAN_KEYS]
    done = [0]

    def progress(n_done: int) -> None:
        if advance is not None:
            advance(n_done - done[0])
        done[0] = n_done

    # the batch path (invstat.batch): equal to one-at-a-time solves, one call for the sweep
    forces, loads, diag = solve_batch(model, criterion, plans[cols], options=options, params=params,
                                      diagnostics=True, progress=progress,
                                      outputs=("forces", "condylar_loads"))
    out = forces.to_numpy(dtype=float, copy=True)
    # columns (support, field), the fields of CONDYLAR_FIELDS for each support in turn
    fields = list(CONDYLAR_FIELDS)
    values = loads.to_numpy(dtype=float).reshape(len(loads), -1, len(fields))
    Q = values[:, :, [fields.index(q) for q in QUANTITIES]].copy()
    status = diag.table["status"].to_numpy()
    bad = ~np.isin(status, list(SOLVED))
    out[bad] = np.nan
    Q[bad] = np.nan
    if notes is not None:
        for label, st, msg in zip(plans.index, status, diag.table["message"], strict=True):
            if st != "optimal":
                notes.items.append(f"{label}: {st}: {' '.join(str(msg).split())}")
    return out, Q


@contextlib.contextmanager
def _progress(total: int, description: str, enabled: bool | None) -> Iterator[Callable]:
    """A rich progress bar on stderr; ``enabled=None`` means "only on a terminal"."""
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        yield lambda n=1: None
        return
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(description, total=total)

        def advance(n: int = 1) -> None:
            bar.advance(task, n)

        yield advance


# -- tables ---------------------------------------------------------------------------------
def _base_name(name: str) -> str:
    for suffix in ("_right", "_left"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def muscle_columns(model: Model) -> dict[str, str]:
    """Muscle name -> Table 3 column label, in the paper's column order.

    Working-side muscles first (``SMw, DMw, MPw, ATw, MTw, PTw`` for the bundled names), then
    balancing-side (``...b``), then midline muscles; a muscle whose name (without ``_right`` /
    ``_left``) is not in :data:`ABBREVIATIONS` keeps its own name as label.
    """
    roles = model.muscle_roles()
    order = {abbr: i for i, abbr in enumerate(ABBREVIATIONS)}
    pos = {n: i for i, n in enumerate(model.muscles)}

    def key(name):
        base = _base_name(name)
        rank = {"working": 0, "balancing": 1}.get(roles[name], 2)
        return (rank, order.get(base, len(order)), pos[name])

    out, used = {}, set()
    for name in sorted(model.muscles, key=key):
        base = _base_name(name)
        label = name
        if base in ABBREVIATIONS and roles[name] in _ROLE_SUFFIX:
            label = ABBREVIATIONS[base] + _ROLE_SUFFIX[roles[name]]
        if label in used:
            label = name
        used.add(label)
        out[name] = label
    return out


def percent_change(forces: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``100 (F - F0) / F0`` (percent); NaN where the state-0 force is (numerically) zero
    (below ``tolerances.STUDY_ZERO_FORCE_RTOL`` times the largest state-0 force).

    Parameters
    ----------
    forces : (N, n) float, N
    reference : (n,) or (N, n) float, N
        One state 0 for every row, or a state 0 per row (its own scale each; a row without a
        finite entry gives NaN).
    """
    ref = np.asarray(reference, float)
    a = np.abs(ref)
    scale = np.max(np.where(np.isnan(a), -np.inf, a), axis=-1, keepdims=True,
                   initial=-np.inf)  # the largest non-NaN entry (nanmax), per row
    scale = np.where(scale == -np.inf, 0.0, scale)
    ok = a > tol.STUDY_ZERO_FORCE_RTOL * np.maximum(scale, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 100.0 * (np.asarray(forces, float) - ref) / np.where(ok, ref, np.nan)
    return out


def _table3_rows(cases: pd.DataFrame) -> Iterator[tuple[str, float, int]]:
    """``(parameter, value, row of cases)`` in Table 3 order: per parameter, its values sorted,
    the state-0 row (row 0) as its value 0."""
    for key in dict.fromkeys(cases["parameter"].iloc[1:]):
        sel = np.flatnonzero((cases["parameter"] == key).to_numpy())
        vals = cases["value"].to_numpy()[sel]
        entries = sorted([(0.0, 0), *((float(v), int(s)) for v, s in zip(vals, sel,
                                                                          strict=True))])
        for v, s in entries:
            yield key, v, s


def _table3(cases: pd.DataFrame, forces: np.ndarray, columns: dict[str, str],
            muscle_order: Sequence[str]) -> pd.DataFrame:
    """Percentage change, rows (parameter, value) with a 0 row per parameter (state 0)."""
    F0 = forces[0]
    pct = percent_change(forces, F0)
    idx = [muscle_order.index(n) for n in columns]
    rows, index = [], []
    for key, v, s in _table3_rows(cases):
        rows.append(pct[s, idx])
        index.append((key, v))
    return pd.DataFrame(np.array(rows).reshape(len(rows), len(idx)),
                        index=pd.MultiIndex.from_tuples(index, names=["parameter", "value"]),
                        columns=list(columns.values()))


#: The paper's published Table 3 blocks shipped in ``invstat/data`` (plan key -> file).
PAPER_TABLE3_FILES: dict[str, str] = {"dtr": "table3_distal_translation_pct.csv",
                                      "drot": "table3_distal_rotation_pct.csv"}
#: What to say wherever the paper's Table 3 is shown beside ours.
PAPER_TABLE3_SOURCE = ("Pachnicz & Strozyk (2021), Table 3 (invstat/data/table3_*.csv); their "
                       "geometry differs, and their drot sign is probably opposite to ours "
                       "(docs/paper-reproduction.md)")


def paper_table3() -> pd.DataFrame:
    """The paper's published Table 3 (percentage change against state 0), as shipped.

    Only the distal blocks (``dtr``, ``drot``) are usable as numbers; the proximal block of
    the published text is garbled.

    Returns
    -------
    DataFrame, percent
        Index (``parameter``, ``value``: mm or deg, including 0), columns the paper's labels
        ``SMw, DMw, MPw, ATw, MTw, PTw, SMb, ..., PTb`` (w = working side, b = balancing side).
    """
    parts = []
    for key, name in PAPER_TABLE3_FILES.items():
        with resources.files("invstat.data").joinpath(name).open(encoding="utf-8") as fh:
            df = pd.read_csv(fh, comment="#")
        values = df.pop(df.columns[0]).astype(float)
        df.index = pd.MultiIndex.from_arrays([[key] * len(df), values.to_numpy()],
                                             names=["parameter", "value"])
        parts.append(df.astype(float))
    return pd.concat(parts)


# -- superposition --------------------------------------------------------------------------
def superposition_estimate(cases: pd.DataFrame, forces: np.ndarray, plans: pd.DataFrame, *,
                           interpolation: str = "cubic") -> np.ndarray:
    """The paper's estimate for combined displacements: state 0 plus the sum of the
    single-displacement differences.

    ``F_est(plan) = F0 + sum_k [f_k(plan_k) - F0]`` where ``f_k`` is the single-displacement
    curve of key ``k`` (from the sweep), interpolated between grid points.

    Parameters
    ----------
    cases : DataFrame
        The sweep plans (:func:`single_displacements`): columns ``parameter`` and ``value``,
        first row state 0.
    forces : (len(cases), n) float, N
        Forces of the sweep (:func:`_solve_plans`).
    plans : DataFrame
        Combinations (columns are plan keys).
    interpolation : {"cubic", "linear"}
        Cubic spline (not-a-knot) or piecewise-linear between grid points.

    Returns
    -------
    (len(plans), n) float, N

    Raises
    ------
    PlanError
        A non-zero key that the sweep did not cover or a value outside its range (no
        extrapolation).
    """
    from scipy.interpolate import make_interp_spline

    if interpolation not in ("cubic", "linear"):
        raise PlanError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
    F0 = forces[0]
    curves = {}
    for key in dict.fromkeys(cases["parameter"].iloc[1:]):
        sel = np.flatnonzero((cases["parameter"] == key).to_numpy())
        x = np.concatenate([[0.0], cases["value"].to_numpy()[sel]])
        y = np.vstack([F0, forces[sel]])
        order = np.argsort(x)
        x, y = x[order], y[order]
        k = 3 if (interpolation == "cubic" and len(x) >= 4) else 1
        curves[key] = (x, make_interp_spline(x, y, k=k, axis=0))
    est = np.tile(F0, (len(plans), 1)).astype(float)
    for key in [k for k in plans.columns if k in PLAN_KEYS]:
        vals = plans[key].to_numpy(float)
        if not np.any(vals != 0.0):
            continue
        if key not in curves:
            raise PlanError(f"plan key {key!r} is not in the single-displacement sweep, so "
                            "the superposition estimate cannot use it")
        x, spline = curves[key]
        bad = (vals < x[0] - 1e-9) | (vals > x[-1] + 1e-9)
        if bad.any():
            raise PlanError(f"plan key {key!r}: value {vals[bad][0]:g} is outside the swept "
                            f"range [{x[0]:g}, {x[-1]:g}]; the estimate does not extrapolate")
        nz = vals != 0.0
        est[nz] += spline(vals[nz]) - F0
    return est


def _relative_error(estimate: np.ndarray, full: np.ndarray) -> np.ndarray:
    """``100 (estimate - full) / full`` per row; NaN where the full force is (numerically)
    zero, e.g. a muscle an optimisation criterion leaves unrecruited."""
    return percent_change(estimate, np.asarray(full, float))


def _error_summary(errors: pd.DataFrame, kinds: pd.Series) -> pd.DataFrame:
    """Max and 95th percentile of |error| per muscle and group of combinations (percent)."""
    stats = ("max_abs_pct", "p95_abs_pct", "mean_abs_pct", "share_below_0.1_pct")
    groups = list(dict.fromkeys(kinds))
    E = np.abs(errors.to_numpy(float))
    k = np.asarray(kinds)
    values = np.full((len(groups), len(stats), E.shape[1] + 1), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN muscle: NaN, as pandas
        for g, kind in enumerate(groups):
            e = E[k == kind]
            values[g, 0, :-1] = np.nanmax(e, axis=0)
            values[g, 1, :-1] = np.nanquantile(e, 0.95, axis=0)
            values[g, 2, :-1] = np.nanmean(e, axis=0)
            # the paper's "accuracy above 99.9%": share of combinations with |error| < 0.1%
            values[g, 3, :-1] = np.mean(e < 0.1, axis=0)
            # over all muscles: the maximum of the maxima; the rest over all values
            values[g, 0, -1] = np.nanmax(values[g, 0, :-1])
            flat = e.ravel()
            flat = flat[np.isfinite(flat)]
            if flat.size:
                values[g, 1:, -1] = (float(np.quantile(flat, 0.95)), float(flat.mean()),
                                     float(np.mean(flat < 0.1)))
            else:
                values[g, 1:, -1] = np.nanmax(values[g, 1:, :-1], axis=1)
    index = product_index([groups, stats], ["group", "statistic"])
    return pd.DataFrame(values.reshape(len(groups) * len(stats), -1), index=index,
                        columns=[*errors.columns, "all_muscles"])


# -- the study ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class BSSOStudy:
    """Results of :func:`run_bsso` (immutable; write them with :meth:`write`).

    Attributes
    ----------
    model_name : str
    criterion : str
    options : dict
    columns : dict of str to str
        Muscle name -> Table 3 label (``SMw`` ...).
    cases : DataFrame
        The sweep plans (:func:`single_displacements`).
    forces : DataFrame, N
        Sweep forces: index = case, columns = muscle names.
    table3 : DataFrame, percent
        Change against state 0; index (parameter, value), columns = labels.
    combinations : DataFrame
        Combination plans with column ``kind`` ("planned", "random", "random_n").
    full : DataFrame, N
        Full solve of every combination (columns = labels).
    estimate : DataFrame, N
        Superposition estimate of every combination (columns = labels).
    error : DataFrame, percent
        ``100 (estimate - full) / full`` per combination and muscle.
    error_summary : DataFrame, percent
        Max / 95th percentile / mean |error| per group and muscle (+ ``all_muscles``).
    skipped_keys : dict of str to str
        Plan keys the model cannot be swept over, with the reason.
    notes : tuple of str
        Cases that failed or were flagged inaccurate.
    interpolation : str
    params : dict of str to float
        Model-parameter overrides the study was run with.
    uncertainty : DataFrame or None
        With ``uncertainty=`` presets: one row per Table 3 entry, index (parameter, value,
        muscle label): ``pct`` (the entry), ``sd``, ``q025``, ``q975`` (its 95 % interval,
        percentage points) and ``stands_out`` (the interval excludes 0); see
        :func:`table3_uncertainty`.
    uncertainty_info : dict
        The presets, method, samples and inputs behind :attr:`uncertainty`.
    condylar_loads : DataFrame
        Sweep condylar loads: index = case, columns (support, quantity) with the
        :data:`invstat.condylar.QUANTITIES` (compressive N, magnitude N, angle deg).
    condylar_table3 : DataFrame, percent
        Like :attr:`table3` for the condylar loads: change of every support's compressive
        load and magnitude against state 0; columns ``"SUPPORT compressive"``,
        ``"SUPPORT magnitude"``.
    condylar_full, condylar_estimate, condylar_error, condylar_error_summary : DataFrame
        The superposition check of the same condylar-load columns (N, N, percent, summary).
    condylar_note : str or None
        What statics leaves indeterminate about them (magnitudes of two ball condyles
        depend on the split of the axial reactions; see :mod:`invstat.condylar`).
    """

    model_name: str
    criterion: str
    options: dict
    columns: dict
    cases: pd.DataFrame
    forces: pd.DataFrame
    table3: pd.DataFrame
    combinations: pd.DataFrame
    full: pd.DataFrame
    estimate: pd.DataFrame
    error: pd.DataFrame
    error_summary: pd.DataFrame
    skipped_keys: dict
    notes: tuple
    interpolation: str
    params: dict = dataclasses.field(default_factory=dict)
    uncertainty: pd.DataFrame | None = None
    uncertainty_info: dict = dataclasses.field(default_factory=dict)
    condylar_loads: pd.DataFrame | None = None
    condylar_table3: pd.DataFrame | None = None
    condylar_full: pd.DataFrame | None = None
    condylar_estimate: pd.DataFrame | None = None
    condylar_error: pd.DataFrame | None = None
    condylar_error_summary: pd.DataFrame | None = None
    condylar_note: str | None = None

    @property
    def max_error_pct(self) -> dict[str, float]:
        """Largest |superposition error| (percent) per group of combinations."""
        s = self.error_summary
        return {g: float(s.loc[(g, "max_abs_pct"), "all_muscles"])
                for g in dict.fromkeys(s.index.get_level_values(0))}

    @property
    def error_N(self) -> pd.DataFrame:
        """``estimate - full`` per combination and muscle label (N)."""
        return self.estimate - self.full

    @property
    def max_error_N(self) -> dict[str, float]:
        """Largest |superposition error| (N) per group of combinations."""
        kinds = self.combinations["kind"].to_numpy()
        e = self.error_N.abs().to_numpy()
        out = {}
        for g in dict.fromkeys(kinds):
            v = e[kinds == g]
            out[g] = float(np.nanmax(v)) if np.isfinite(v).any() else float("nan")
        return out

    @property
    def relative_error_reason(self) -> str | None:
        """Why percentage superposition errors mean nothing for this study, or None.

        A percentage divides by the full-solve force; where a criterion leaves a muscle
        (almost) unloaded (``min_force`` carries the whole moment on one or two muscles) that
        force is zero or tiny and the percentage explodes (1e8 %). The errors are then
        reported in N (:attr:`error_N`, :attr:`max_error_N`). The test: a muscle that carries
        less than ``tolerances.STUDY_RELATIVE_ERROR_MIN_SHARE`` of the largest force of its
        state, in state 0 or in any solved combination.
        """
        labels = list(self.columns.values())
        names = list(self.columns)
        rows = [self.forces.loc[self.forces.index[0], names].to_numpy(float)]
        rows += list(self.full[labels].to_numpy(float))
        low = np.zeros(len(labels), bool)
        for f in rows:
            if not np.isfinite(f).all():
                continue  # a failed solve: reported in the notes
            top = np.max(np.abs(f))
            if top > 0:
                low |= np.abs(f) < tol.STUDY_RELATIVE_ERROR_MIN_SHARE * top
        if not low.any():
            return None
        which = [lb for lb, flag in zip(labels, low, strict=True) if flag]
        shown = ", ".join(which[:6]) + (", ..." if len(which) > 6 else "")
        return (f"{len(which)} of {len(labels)} muscles ({shown}) carry less than "
                f"{100 * tol.STUDY_RELATIVE_ERROR_MIN_SHARE:g} % of the largest force in state 0 "
                f"or in a combination under {self.criterion}, so a percentage of their force "
                "divides by (almost) zero; the superposition errors are given in N")

    @property
    def agrees_with_paper(self) -> bool:
        """True when the superposition errors of the 10 seeded combinations (the paper's
        setting: 5 planned, 5 random) are all within the paper's 1.2%.

        The larger random sample is reported beside it (:attr:`max_error_pct`), not folded in.
        """
        if self.relative_error_reason is not None:
            return False  # the paper's criterion is a percentage, undefined here
        vals = [v for g, v in self.max_error_pct.items() if g in ("planned", "random")]
        return bool(vals) and all(np.isfinite(v) and v <= PAPER_MAX_ERROR_PCT for v in vals)

    def share_within(self, limit_pct: float = PAPER_MAX_ERROR_PCT) -> dict[str, float]:
        """Fraction of combinations per group whose every muscle error is within
        ``limit_pct`` (percent)."""
        kinds = self.combinations["kind"].to_numpy()
        worst = self.error.abs().max(axis=1).to_numpy()
        return {g: float(np.mean(worst[kinds == g] <= limit_pct)) for g in dict.fromkeys(kinds)}

    def extremes(self) -> pd.DataFrame:
        """Min and max percentage change per parameter over all muscles."""
        t = self.table3
        g = t.groupby(level="parameter", sort=False)
        return pd.DataFrame({"min_pct": g.min().min(axis=1), "max_pct": g.max().max(axis=1),
                             "max_abs_pct": g.apply(lambda d: d.abs().max().max())})

    def summary(self) -> str:
        """A plain-text summary (extremes per parameter, superposition agreement)."""
        lines = [f"BSSO study | model {printable(self.model_name)} | criterion {self.criterion}"
                 + (f" {self.options}" if self.options else "")
                 + (" | params " + ", ".join(f"{k}={v:g}" for k, v in self.params.items())
                    if self.params else "")]
        ex = self.extremes()
        lines.append("percentage change of the muscle forces against state 0:")
        for key, row in ex.iterrows():
            lines.append(f"  {key:12s} {row['min_pct']:+8.2f} .. {row['max_pct']:+8.2f} %")
        reason = self.relative_error_reason
        max_n = self.max_error_N
        for g, v in self.max_error_pct.items():
            n = int((self.combinations["kind"] == g).sum())
            if reason is not None:
                lines.append(f"superposition ({g}, {n} combinations): max |error| "
                             f"{max_n[g]:.4g} N")
                continue
            p95 = float(self.error_summary.loc[(g, "p95_abs_pct"), "all_muscles"])
            acc = float(self.error_summary.loc[(g, "share_below_0.1_pct"), "all_muscles"])
            within = self.share_within()[g]
            lines.append(f"superposition ({g}, {n} combinations): max |error| {v:.3f} % "
                         f"({max_n[g]:.3g} N), 95th percentile {p95:.3f} %, {100 * acc:.0f} % "
                         f"of values within 0.1 %, {100 * within:.1f} % of combinations within "
                         "1.2 %")
        if reason is not None:
            lines.append(f"errors in N, not percent: {reason}")
            lines.append("the 10 seeded combinations agree with the paper (max error <= 1.2 %): "
                         "not assessed (the paper's measure is a percentage)")
        else:
            lines.append("the 10 seeded combinations agree with the paper (max error <= 1.2 %): "
                         + ("yes" if self.agrees_with_paper else "no"))
        if self.condylar_table3 is not None:
            ct = self.condylar_table3
            g = ct.groupby(level="parameter", sort=False)
            lo, hi = g.min(), g.max()
            lines.append("percentage change of the condylar loads against state 0 "
                         "(min .. max per displacement):")
            for col in ct.columns:
                lines.append(f"  {col:28s} " + "; ".join(
                    f"{k} {lo.loc[k, col]:+.1f}..{hi.loc[k, col]:+.1f}" for k in lo.index))
            if self.condylar_error_summary is not None:
                es = self.condylar_error_summary
                groups = dict.fromkeys(es.index.get_level_values(0))
                worst = {gk: float(es.loc[(gk, "max_abs_pct"), "all_muscles"]) for gk in groups}
                lines.append("superposition of the condylar loads: max |error| "
                             + ", ".join(f"{gk} {v:.3f} %" for gk, v in worst.items()))
            if self.condylar_note:
                lines.append(f"condylar loads: {self.condylar_note}")
        if self.uncertainty is not None:
            u = self.uncertainty
            moved = u[u.index.get_level_values("value") != 0.0]
            info = self.uncertainty_info
            lines.append(f"uncertainty ({', '.join(info['presets'])}, {info['method']}): "
                         f"{int(moved['stands_out'].sum())} of {len(moved)} Table 3 entries "
                         "stand out of the noise (their 95 % interval excludes 0):")
            for key, g in moved.groupby(level="parameter", sort=False):
                lines.append(f"  {key:12s} {int(g['stands_out'].sum()):4d} of {len(g):4d}; "
                             f"largest 95 % half-width "
                             f"{float(np.nanmax((g['q975'] - g['q025']) / 2)):.2f} points")
        for k, why in self.skipped_keys.items():
            lines.append(f"skipped plan key {k}: {why}")
        if self.notes:
            lines.append(f"{len(self.notes)} case(s) did not solve cleanly:")
            lines.extend(f"  {n}" for n in self.notes[:10])
        return "\n".join(lines)

    def condylar_superposition_table(self) -> pd.DataFrame:
        """Long table of the condylar-load superposition check: one row per combination and
        load column: ``full``, ``estimate`` (N) and ``error_pct``."""
        if self.condylar_full is None or self.condylar_estimate is None \
                or self.condylar_error is None:
            raise ValueError("this study has no condylar loads (built without them)")
        full = self.condylar_full.stack().rename("full")
        est = self.condylar_estimate.stack().rename("estimate")
        err = self.condylar_error.stack().rename("error_pct")
        out = pd.concat([full, est, err], axis=1)
        out.index.names = ["case", "load"]
        return out
    def paper_comparison(self) -> pd.DataFrame:
        """Our Table 3 beside the paper's (:func:`paper_table3`), row by row.

        Returns
        -------
        DataFrame, percent
            Index (``parameter``, ``value``, ``source``) with source ``"invstat"`` (this
            study) or ``"paper"``, for every displacement both tables have; columns the
            muscle labels both have. Empty when there is nothing in common (a model whose
            labels or plan keys are not the paper's).
        """
        paper = paper_table3()
        cols = [c for c in self.table3.columns if c in paper.columns]
        rows = [i for i in self.table3.index if i in paper.index and i[1] != 0.0]
        if not cols or not rows:
            return pd.DataFrame(columns=cols, index=pd.MultiIndex.from_tuples(
                [], names=["parameter", "value", "source"]))
        ours = self.table3.loc[rows, cols]
        theirs = paper.loc[rows, cols]
        out = pd.concat({"invstat": ours, "paper": theirs}, names=["source"])
        out = out.reorder_levels(["parameter", "value", "source"])
        return out.loc[[(*r, src) for r in rows for src in ("invstat", "paper")]]

    def superposition_table(self) -> pd.DataFrame:
        """Long table: one row per combination and muscle label: ``full_N``, ``estimate_N``,
        ``error_N`` and ``error_pct`` (the plans are in :attr:`combinations`)."""
        full = self.full.stack().rename("full_N")
        est = self.estimate.stack().rename("estimate_N")
        err_n = self.error_N.stack().rename("error_N")
        err = self.error.stack().rename("error_pct")
        out = pd.concat([full, est, err_n, err], axis=1)
        out.index.names = ["case", "muscle"]
        return out

    def write(self, out: str | Path, *, figures: bool = True) -> list[Path]:
        """Write the study's CSVs (and PNG figures) into the folder ``out`` as one set.

        Files: ``table3.csv`` (percent), ``forces.csv`` (N), ``combinations.csv`` (plans),
        ``superposition.csv`` (full, estimate, error in N and percent per combination and
        muscle), ``superposition_summary.csv``, ``summary.txt``, ``table3_vs_paper.csv``
        (:meth:`paper_comparison`, when the model has the paper's muscles),
        ``table3_uncertainty.csv`` (with ``uncertainty=``), ``condylar_table3.csv``
        (percent), ``condylar_loads.csv`` (N, deg), ``condylar_superposition.csv`` and, with
        ``figures``, ``sweep.png`` (the paper's published values as markers) and
        ``superposition.png`` (in N where percentages mean nothing,
        :attr:`relative_error_reason`). All are written to a hidden
        staging folder first and moved into ``out`` together
        (:func:`invstat.io.output_folder`): an interrupted or failed write leaves ``out`` as it
        was.

        Returns
        -------
        list of Path
        """
        out = Path(out)
        with output_folder(out) as stage:
            staged = self._write_files(stage, figures)
        return [out / p.relative_to(stage) for p in staged]

    def _write_files(self, out: Path, figures: bool) -> list[Path]:
        paths = [
            write_with(out / "table3.csv", lambda p: self.table3.to_csv(p, float_format="%.4f")),
            write_with(out / "forces.csv", lambda p: self.forces.to_csv(p, float_format="%.6f")),
            write_with(out / "combinations.csv",
                       lambda p: self.combinations.to_csv(p, float_format="%.6f")),
            write_with(out / "superposition.csv",
                       lambda p: self.superposition_table().to_csv(p, float_format="%.6f")),
            write_with(out / "superposition_summary.csv",
                       lambda p: self.error_summary.to_csv(p, float_format="%.6f")),
            write_text_atomic(out / "summary.txt", self.summary() + "\n"),
        ]
        if self.uncertainty is not None:
            u = self.uncertainty
            paths.append(write_with(out / "table3_uncertainty.csv",
                                    lambda p: u.to_csv(p, float_format="%.4f")))
        if self.condylar_table3 is not None and self.condylar_loads is not None:
            ct, cl = self.condylar_table3, self.condylar_loads
            paths.append(write_with(out / "condylar_table3.csv",
                                    lambda p: ct.to_csv(p, float_format="%.4f")))
            paths.append(write_with(out / "condylar_loads.csv",
                                    lambda p: cl.to_csv(p, float_format="%.6f")))
            paths.append(write_with(out / "condylar_superposition.csv",
                                    lambda p: self.condylar_superposition_table().to_csv(
                                        p, float_format="%.6f")))
        paper = self.paper_comparison()
        if len(paper):
            paths.append(write_with(out / "table3_vs_paper.csv",
                                    lambda p: paper.to_csv(p, float_format="%.4f")))
        if figures:
            reason = self.relative_error_reason
            band = None
            if self.uncertainty is not None:
                band = (self.uncertainty["q025"].unstack("muscle")[list(self.table3.columns)],
                        self.uncertainty["q975"].unstack("muscle")[list(self.table3.columns)])
            title = f"{for_figure(self.model_name)}, {self.criterion}"
            paths.append(plot_sweep(self.table3, out / "sweep.png", title=title,
                                    paper=paper_table3() if len(paper) else None,
                                    muscle_names=MUSCLE_NAMES, band=band))
            paths.append(plot_superposition(
                self.error if reason is None else self.error_N, self.combinations["kind"],
                out / "superposition.png", title=title, unit="%" if reason is None else "N"))
            if self.condylar_table3 is not None:
                paths.append(plot_sweep(self.condylar_table3, out / "condylar_sweep.png",
                                        title=f"{title}: condylar loads",
                                        ylabel="condylar load change (%)"))
        return paths


def _criterion_name(criterion) -> str:
    return criterion if isinstance(criterion, str) else getattr(criterion, "name", "?")


def run_bsso(model: str | Path | Model = "default", criterion="spring", *,
             options: Mapping[str, Any] | None = None,
             params: Mapping[str, float] | None = None, n_random: int = 1000, seed: int = 2021,
             interpolation: str = "cubic", progress: bool | None = None,
             uncertainty: str | Sequence[str] | None = None,
             uncertainty_method: str = "delta",
             uncertainty_samples: int | None = None) -> BSSOStudy:
    """Run the paper's BSSO study on a model under one criterion.

    1. The sweep (:func:`single_displacements` over the keys the model supports) and its
       Table 3 (percentage change of every force against state 0).
    2. The superposition estimate (:func:`superposition_estimate`) against the full solve for
       the 10 :func:`seeded_combinations` and ``n_random`` :func:`random_combinations`
       (seed ``seed + 1``), with the error per muscle.

    Parameters
    ----------
    model : str, path or Model
    criterion : str or Criterion
    options : mapping, optional
        Criterion options.
    params : mapping, optional
        Model-parameter overrides (dotted names, as ``params`` of :func:`invstat.solve`;
        ``invstat params MODEL`` lists them), applied to every case of the study.
    n_random : int, default 1000
        Number of random combinations for the error distribution (0 to skip).
    seed : int
        Seed of the random combinations.
    interpolation : {"cubic", "linear"}
    progress : bool or None
        Show a progress bar (None: only when stderr is a terminal).
    uncertainty : str or sequence of str, optional
        Presets of :data:`invstat.studies.uncertainty.PRESETS` (e.g. ``"plan_execution"``):
        add the 95 % interval of every Table 3 entry (:func:`table3_uncertainty`).
    uncertainty_method : {"delta", "montecarlo"}
    uncertainty_samples : int, optional
        Monte Carlo samples per entry (default 2000).

    Returns
    -------
    BSSOStudy

    Raises
    ------
    InvstatError
        When state 0 itself cannot be solved (bad model, unknown criterion, mechanism...).
    """
    _check_study_arguments(n_random, seed, interpolation)
    m = load_model(model)
    keys, skipped = sweep_keys(m)
    cases = single_displacements(keys)
    combos = seeded_combinations(seed, keys)
    if n_random:
        rnd = random_combinations(n_random, seed + 1, keys=keys, prefix="N")
        rnd.insert(0, "kind", f"random_{n_random}")
        combos = pd.concat([combos, rnd])
    # state 0 first, outside the loop: a criterion that cannot run raises here, clearly
    params = {k: float(v) for k, v in (params or {}).items()}
    ref = solve(m, criterion, options=options, params=params)
    if not has_solution(ref.status):
        raise InvstatError(f"criterion {_criterion_name(criterion)!r}: the preoperative state "
                           f"did not solve ({ref.status}): {ref.message}")
    notes = _Notes()
    with _progress(len(cases) + len(combos),
                   f"BSSO study ({_criterion_name(criterion)})", progress) as advance:
        F, QF = _solve_plans(m, criterion, cases, options=options, params=params,
                             advance=advance, notes=notes)
        full, Qfull = _solve_plans(m, criterion, combos, options=options, params=params,
                                   advance=advance, notes=notes)
    columns = muscle_columns(m)
    names = list(m.muscles)
    idx = [names.index(n) for n in columns]
    labels = list(columns.values())
    # the condylar loads: Table-3-like changes and the same superposition check
    supports = list(m.supports)
    lcols = [f"{sup} {q}" for sup in supports for q in _LOAD_QUANTITIES]
    lsel = [QUANTITIES.index(q) for q in _LOAD_QUANTITIES]
    LF = QF[:, :, lsel].reshape(len(cases), -1)
    Lfull = Qfull[:, :, lsel].reshape(len(combos), -1)
    # one estimate of the forces and the loads together (the curves are column-wise)
    both = superposition_estimate(cases, np.hstack([F, LF]), combos,
                                  interpolation=interpolation)
    est, lest = both[:, :F.shape[1]], both[:, F.shape[1]:]
    err = _relative_error(est, full)
    full_df = pd.DataFrame(full[:, idx], index=combos.index, columns=labels)
    est_df = pd.DataFrame(est[:, idx], index=combos.index, columns=labels)
    err_df = pd.DataFrame(err[:, idx], index=combos.index, columns=labels)
    lcolumns = dict(zip(lcols, lcols, strict=True))
    lerr = _relative_error(lest, Lfull)
    lerr_df = pd.DataFrame(lerr, index=combos.index, columns=lcols)
    unc = None
    unc_info: dict[str, Any] = {}
    if uncertainty:
        presets = [uncertainty] if isinstance(uncertainty, str) else list(uncertainty)
        unc, unc_info = table3_uncertainty(
            m, criterion, cases, F, columns, presets=presets, options=options, params=params,
            method=uncertainty_method, samples=uncertainty_samples, seed=seed)
    return BSSOStudy(
        model_name=m.name or str(model), criterion=_criterion_name(criterion),
        options=dict(options or {}), columns=columns, cases=cases,
        forces=pd.DataFrame(F, index=cases.index, columns=names),
        table3=_table3(cases, F, columns, names), combinations=combos, full=full_df,
        estimate=est_df, error=err_df, error_summary=_error_summary(err_df, combos["kind"]),
        skipped_keys=skipped, notes=tuple(notes.items), interpolation=interpolation,
        params=params,
        uncertainty=unc, uncertainty_info=unc_info,
        condylar_loads=pd.DataFrame(QF.reshape(len(cases), -1), index=cases.index,
                                    columns=product_index([supports, QUANTITIES],
                                                          ["support", "quantity"])),
        condylar_table3=_table3(cases, LF, lcolumns, lcols),
        condylar_full=pd.DataFrame(Lfull, index=combos.index, columns=lcols),
        condylar_estimate=pd.DataFrame(lest, index=combos.index, columns=lcols),
        condylar_error=lerr_df,
        condylar_error_summary=_error_summary(lerr_df, combos["kind"]),
        condylar_note=(None if ref.condylar_loads is None or ref.condylar_loads.all_determinate
                       else ref.condylar_loads.note))


#: The condylar-load quantities of the study's Table-3-like table (percent changes).
_LOAD_QUANTITIES = ("compressive", "magnitude")


# -- uncertainty of Table 3 -----------------------------------------------------------------
def table3_uncertainty(model: Model, criterion, cases: pd.DataFrame, forces: np.ndarray,
                       columns: Mapping[str, str], *, presets: Sequence[str],
                       options: Mapping[str, Any] | None = None,
                       params: Mapping[str, float] | None = None, method: str = "delta",
                       samples: int | None = None, seed: int = 2021
                       ) -> tuple[pd.DataFrame, dict]:
    """The 95 % interval of every Table 3 entry under documented input errors.

    Entry ``P = 100 (F(d) / F(0) - 1)`` for the planned displacement ``d``. An error of a plan
    key (``plan_execution``) acts on the operated state only: the executed displacement is
    ``d + e`` while the preoperative state has no osteotomy. An error of a model parameter
    (``landmarks``, ``pcsa``) is the same in both states (one patient). ``"delta"``: the
    first-order SD of ``P`` from the exact Jacobians of both states
    (:func:`invstat.jacobian_batch`), interval ``P +- 1.96 SD``; ``"montecarlo"``: ``samples``
    draws per entry (common to all entries) solved by :func:`invstat.solve_batch`, quantiles
    of ``P``.

    Parameters
    ----------
    model : Model
    criterion : str or Criterion
    cases : DataFrame
        The sweep (:func:`single_displacements`), first row state 0.
    forces : (len(cases), n) float, N
        Its forces.
    columns : mapping of muscle name to label
    presets : sequence of str
    options : mapping, optional
    params : mapping, optional
        Model-parameter overrides of the study (the nominal values of model-parameter inputs).
    method : {"delta", "montecarlo"}
    samples : int, optional
        Monte Carlo draws (default 2000, at least 100).
    seed : int

    Returns
    -------
    table : DataFrame
        Index (parameter, value, muscle): ``pct``, ``sd``, ``q025``, ``q975``, ``stands_out``;
        the state-0 rows (value 0) have no spread.
    info : dict
        ``presets``, ``method``, ``samples``, ``inputs`` (name -> SD).
    """
    if method not in ("delta", "montecarlo"):
        raise PlanError(f"the study's uncertainty method must be 'delta' or 'montecarlo', got "
                        f"{method!r}")
    inputs = resolve_inputs(model, presets=presets, params=params)
    names = [s_.name for s_ in inputs]
    sd = np.array([s_.sd for s_ in inputs])
    is_plan = np.array([n in PLAN_KEYS for n in names])
    order = list(model.muscles)
    idx = [order.index(n) for n in columns]
    F = np.asarray(forces, float)
    F0 = F[0]
    plans = cases[list(PLAN_KEYS)]
    info: dict[str, Any] = {"presets": list(presets), "method": method,
                            "inputs": {s_.name: s_.sd for s_ in inputs}}
    if method == "delta":
        _, jac = jacobian_batch(model, criterion, plans, wrt=names, options=options,
                                params=params)
        J = jac.to_numpy().reshape(len(cases), len(order), len(names))  # (case, muscle, q)
        J0 = np.where(is_plan[None, :], 0.0, J[0])  # the preoperative state: no plan error
        with np.errstate(divide="ignore", invalid="ignore"):
            dP = 100.0 * (J / F0[None, :, None]
                          - F[:, :, None] * J0[None, :, :] / (F0**2)[None, :, None])
            sdP = np.sqrt(np.sum((dP * sd) ** 2, axis=2))
        pct = percent_change(F, F0)
        lo, hi = pct - Z975 * sdP, pct + Z975 * sdP
    else:
        n = int(samples if samples is not None else 2000)
        if n < MIN_SAMPLES["montecarlo"]:
            raise PlanError(f"too few samples for the study's Monte Carlo uncertainty: {n}; "
                            f"at least {MIN_SAMPLES['montecarlo']}")
        info["samples"] = n
        X = sample_inputs(inputs, n, np.random.default_rng(seed))
        rows = []
        for c in range(len(cases)):
            Xc = X.copy()
            for j, name in enumerate(names):
                if is_plan[j]:
                    # the planned value plus its execution error; none before surgery
                    Xc[:, j] = (X[:, j] + float(plans.iloc[c][name])) if c else 0.0
            full = {k: float(plans.iloc[c][k]) for k in PLAN_KEYS}
            frame = pd.DataFrame(Xc, columns=names)
            for k in PLAN_KEYS:
                if k not in names:
                    frame[k] = full[k]
            rows.append(frame)
        allp = pd.concat(rows, ignore_index=True)
        Fs, diag = solve_batch(model, criterion, allp, options=options, params=params,
                               diagnostics=True)
        Fa = Fs.to_numpy(dtype=float, copy=True)
        Fa[~np.isin(diag.table["status"].to_numpy(), list(SOLVED))] = \
            np.nan
        Fa = Fa.reshape(len(cases), n, len(order))
        with np.errstate(divide="ignore", invalid="ignore"):
            P = 100.0 * (Fa / Fa[0][None] - 1.0)
        pct = percent_change(F, F0)
        sdP = np.nanstd(P, axis=1, ddof=1)
        lo, hi = np.nanquantile(P, 0.025, axis=1), np.nanquantile(P, 0.975, axis=1)
        sdP[0], lo[0], hi[0] = 0.0, 0.0, 0.0
    records, index = [], []
    for key, v, s_ in _table3_rows(cases):
        for mi, label in zip(idx, columns.values(), strict=True):
            records.append((0.0, 0.0, 0.0, 0.0) if s_ == 0 else
                           (pct[s_, mi], sdP[s_, mi], lo[s_, mi], hi[s_, mi]))
            index.append((key, v, label))
    out = pd.DataFrame(records, columns=["pct", "sd", "q025", "q975"],
                       index=pd.MultiIndex.from_tuples(index,
                                                       names=["parameter", "value", "muscle"]))
    out["stands_out"] = (out["q025"] > 0) | (out["q975"] < 0)
    return out, info


# -- criterion comparison -------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CriterionComparison:
    """The BSSO study under several criteria (:func:`compare_criteria`).

    Attributes
    ----------
    studies : dict of str to BSSOStudy
        Criteria that ran.
    skipped : dict of str to str
        Criteria that could not run on the model, with the reason.
    """

    studies: dict
    skipped: dict

    def long_table(self) -> pd.DataFrame:
        """Percentage change of every criterion: index (criterion, parameter, value)."""
        if not self.studies:
            return pd.DataFrame()
        return pd.concat({n: s.table3 for n, s in self.studies.items()},
                         names=["criterion"])

    def full_recruitment(self) -> list[str]:
        """Criteria that recruit every muscle at state 0 (every percentage change defined)."""
        return [n for n, s in self.studies.items() if s.table3.notna().all().all()]

    def spread(self, criteria: Sequence[str] | None = None) -> pd.DataFrame:
        """Max - min over criteria of the percentage change (percentage points), per
        displacement and muscle: how much the criteria disagree about each change.

        Parameters
        ----------
        criteria : sequence of str, optional
            Restrict to these criteria (e.g. :meth:`full_recruitment`); default all that ran.
            Undefined changes (unrecruited muscles) are left out of the max and min.
        """
        t = self.long_table()
        if t.empty:
            return t
        if criteria is not None:
            t = t[t.index.get_level_values("criterion").isin(list(criteria))]
        g = t.groupby(level=["parameter", "value"], sort=False)
        return g.max() - g.min()

    def summary_table(self) -> pd.DataFrame:
        """Per criterion: the largest |change| per parameter and the superposition errors
        (percent where meaningful, always in N; ``why_not_percent`` says why a criterion's
        percentages are left out, see :attr:`BSSOStudy.relative_error_reason`)."""
        rows = {}
        for name, s in self.studies.items():
            ex = s.extremes()
            row: dict[str, Any] = {f"max_abs_pct_{k}": float(v)
                                   for k, v in ex["max_abs_pct"].items()}
            reason = s.relative_error_reason
            for g, v in s.max_error_pct.items():
                row[f"superposition_max_pct_{g}"] = v if reason is None else float("nan")
            for g, v in s.max_error_N.items():
                row[f"superposition_max_N_{g}"] = v
            row["recruits_every_muscle"] = bool(s.table3.notna().all().all())
            row["agrees_with_paper"] = s.agrees_with_paper
            row["superposition_errors_in"] = "percent" if reason is None else "N"
            row["why_not_percent"] = reason or ""
            rows[name] = row
        return pd.DataFrame(rows).T.rename_axis("criterion")

    def summary(self) -> str:
        lines = [f"criterion comparison: {len(self.studies)} criteria ran, "
                 f"{len(self.skipped)} skipped"]
        if self.studies:
            sp = self.spread()
            by = sp.groupby(level="parameter", sort=False).max().max(axis=1)
            full = self.full_recruitment()
            byf = (self.spread(full).groupby(level="parameter", sort=False).max().max(axis=1)
                   if len(full) > 1 else None)
            lines.append("largest disagreement between criteria (percentage points): all"
                         + (f" | the {len(full)} recruiting every muscle ({', '.join(full)})"
                            if byf is not None else ""))
            for k, v in by.items():
                lines.append(f"  {k:12s} {v:8.2f}"
                             + (f" | {byf[k]:8.2f}" if byf is not None else ""))
            degenerate = []
            for name, s in self.studies.items():
                if s.relative_error_reason is not None:
                    degenerate.append(name)
                    lines.append(f"  {name}: superposition max |error| "
                                 + ", ".join(f"{g} {v:.4g} N" for g, v in s.max_error_N.items())
                                 + " (in N: percentages undefined, see below)")
                    continue
                lines.append(f"  {name}: superposition max |error| "
                             + ", ".join(f"{g} {v:.3f} %" for g, v in s.max_error_pct.items())
                             + ("; the 10 seeded combinations agree with the paper's 1.2 %"
                                if s.agrees_with_paper
                                else "; the 10 seeded combinations do NOT agree with the "
                                "paper's 1.2 %"))
            if degenerate:
                lines.append(f"  {', '.join(degenerate)}: errors in N, not percent, because "
                             "these criteria leave muscles (almost) unloaded in state 0 or in "
                             "some combinations (below "
                             f"{100 * tol.STUDY_RELATIVE_ERROR_MIN_SHARE:g} % of the largest "
                             "force), and a percentage of a zero force is meaningless")
        for name, why in self.skipped.items():
            lines.append(f"skipped {name}: {why}")
        return "\n".join(lines)

    def write(self, out: str | Path, *, figures: bool = True) -> list[Path]:
        """Write ``criteria/`` CSVs (long table, spread, summary, skipped) and one folder per
        criterion (:meth:`BSSOStudy.write`) under ``out``, all as one set (an interrupted or
        failed write leaves ``out`` as it was; see :func:`invstat.io.output_folder`)."""
        out = Path(out)
        with output_folder(out) as stage:
            paths = []
            for name, s in self.studies.items():
                paths += s._write_files(stage / name, figures)
            cdir = stage / "criteria"
            paths.append(write_with(cdir / "table3_all.csv",
                                    lambda p: self.long_table().to_csv(p, float_format="%.4f")))
            paths.append(write_with(cdir / "spread.csv",
                                    lambda p: self.spread().to_csv(p, float_format="%.4f")))
            full = self.full_recruitment()
            paths.append(write_with(cdir / "spread_full_recruitment.csv",
                                    lambda p: self.spread(full).to_csv(p, float_format="%.4f")))
            paths.append(write_with(cdir / "summary.csv",
                                    lambda p: self.summary_table().to_csv(p)))
            skipped = pd.DataFrame({"criterion": list(self.skipped),
                                    "reason": [printable(r) for r in self.skipped.values()]})
            paths.append(write_with(cdir / "skipped.csv",
                                    lambda p: skipped.to_csv(p, index=False)))
            paths.append(write_text_atomic(cdir / "summary.txt", self.summary() + "\n"))
            if figures and self.studies:
                paths.append(plot_comparison(self, cdir / "comparison.png"))
        return [out / p.relative_to(stage) for p in paths]


def compare_criteria(model: str | Path | Model = "default",
                     criteria: Sequence[str] | None = None, *,
                     params: Mapping[str, float] | None = None, n_random: int = 1000,
                     seed: int = 2021, interpolation: str = "cubic",
                     progress: bool | None = None) -> CriterionComparison:
    """The BSSO study under every registered criterion (or the given ones).

    A criterion that cannot run on the model (it raises at state 0, e.g. the spring criterion
    without stiffnesses, or a solver failure) is skipped and its reason recorded.

    Parameters
    ----------
    model : str, path or Model
    criteria : sequence of str, optional
        Default: :func:`invstat.available_criteria`, at the time of the call.
    params, n_random, seed, interpolation, progress
        As for :func:`run_bsso`.

    Returns
    -------
    CriterionComparison
    """
    _check_study_arguments(n_random, seed, interpolation)
    m = load_model(model)
    names = list(registry.available_criteria() if criteria is None else criteria)
    studies, skipped = {}, {}
    for name in names:
        try:
            studies[name] = run_bsso(m, name, params=params, n_random=n_random, seed=seed,
                                     interpolation=interpolation, progress=progress)
        except Exception as exc:  # a criterion that cannot run is recorded, not fatal
            skipped[name] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            continue
        s = studies[name]
        if not np.isfinite(s.table3.to_numpy()).any():
            del studies[name]
            skipped[name] = ("no muscle has a non-zero force at state 0, so there is no "
                             "percentage change")
    return CriterionComparison(studies=studies, skipped=skipped)
