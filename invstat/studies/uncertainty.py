"""The uncertainty of every prediction: muscle forces and condylar loads under uncertain inputs.

``invstat.uncertainty(model, criterion, sd={...})`` propagates independent input errors to
every muscle force and every condylar load (:mod:`invstat.condylar`)::

    u = invstat.uncertainty("default", "spring", plan={"dtr": 5},
                            sd={"dtr": 0.9, "muscles.*.pcsa": "10%"}, method="montecarlo")
    u.table()             # muscles: nominal, mean, sd, q025, q500, q975
    u.to_dict()           # the JSON of `invstat uncertainty --json`

Inputs
    Each key is a plan key (``dtr``, ``drot``, ...) or a model-parameter name
    (:meth:`invstat.Model.parameters`), or a glob pattern over those names
    (``muscles.*.insertion.x``, ``muscles.*.pcsa``). An SD is in the parameter's unit, or
    relative to its nominal value with a ``%`` suffix. Inputs are independent, normal by default
    or uniform (same SD: half-width ``sqrt(3) SD``). :data:`PRESETS` hold documented error
    sizes (plan execution, landmark identification, PCSA).
Methods
    ``"delta"``: the first-order (linear) SD ``sqrt(sum_j (dy/dx_j)^2 var_j)`` from the exact
    Jacobian and the second-order correction of the mean ``y + sum_j d2y/dx_j^2 var_j / 2``
    from the exact Hessian (:func:`invstat.sensitivity`); the interval is the normal one, mean
    +- 1.96 SD. Where a derivative is one-sided (a muscle at a degenerate bound) the delta
    method does not hold: the answer says so and gives no number there.
    ``"montecarlo"``: samples solved by the batch solver (:func:`invstat.solve_batch`); mean,
    SD and the 2.5, 50 and 97.5 % quantiles.
    ``"sobol"``: first- and total-order Sobol indices by SALib (Saltelli's scheme on a scrambled
    Sobol sequence, ``N (q + 2)`` solves for ``q`` inputs) with bootstrap 95 % confidence
    intervals; the statistics come from its ``2 N`` independent rows.
"""

from __future__ import annotations

import fnmatch
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from difflib import get_close_matches
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from invstat.arrays import frozen_array, json_number
from invstat.batch.batch import solve_batch
from invstat.condylar import QUANTITIES, CondylarLoads, condylar_load_jacobian
from invstat.derivatives.sensitivity import parameter_unit, sensitivity
from invstat.errors import InvstatError, OptionError, PlanError
from invstat.io import output_folder, write_text_atomic, write_with
from invstat.model.model import Model, load_model
from invstat.model.parameters import parameter_rule
from invstat.problem.criterion import Criterion
from invstat.problem.registry import make_criterion
from invstat.statics.equilibrium import Equilibrium, equilibrium
from invstat.statics.plan import PLAN_KEYS
from invstat.status import SOLVED, has_solution

__all__ = [
    "DISTRIBUTIONS",
    "METHODS",
    "MIN_SAMPLES",
    "PRESETS",
    "STATISTICS",
    "InputSpread",
    "Preset",
    "Uncertainty",
    "resolve_inputs",
    "sample_inputs",
    "sobol_indices",
    "uncertainty",
]

#: The methods of :func:`uncertainty`.
METHODS: dict[str, str] = {
    "delta": "first-order SD from the exact Jacobian, second-order mean from the Hessian",
    "montecarlo": "random samples solved by the batch solver",
    "sobol": "first- and total-order Sobol indices (SALib, Saltelli scheme)",
}
#: Input distributions (independent inputs; the SD is the distribution's standard deviation).
DISTRIBUTIONS = ("normal", "uniform")
#: The statistics reported for every output, in this order.
STATISTICS = ("mean", "sd", "q025", "q500", "q975")
#: Fewest samples each sampling method accepts (Sobol: the base sample count ``N``).
MIN_SAMPLES = {"montecarlo": 100, "sobol": 64}
#: Default sample counts.
DEFAULT_SAMPLES = {"montecarlo": 10_000, "sobol": 1024}
#: Two-sided 95 % normal quantile (the delta method's interval).
Z975 = 1.959963984540054
_GLOB = set("*?[")


@dataclass(frozen=True)
class Preset:
    """A documented set of input errors.

    Attributes
    ----------
    name : str
    description : str
    sd : tuple of (pattern, SD)
        Glob patterns over parameter names and their SD (a number in the parameter's unit or a
        string ending in ``%``). Patterns that match nothing in a model are skipped.
    source : str
        Where the numbers come from.
    """

    name: str
    description: str
    sd: tuple[tuple[str, float | str], ...]
    source: str


#: Documented error sizes (see ``docs/uncertainty.md``).
PRESETS: dict[str, Preset] = {
    "plan_execution": Preset(
        "plan_execution",
        "how far the executed osteotomy is from the plan: SD 0.9 mm for dtr, 1.4 deg for every "
        "rotation (the keys the model supports)",
        (("dtr", 0.9), ("drot", 1.4), ("yaw_*", 1.4), ("pitch_*", 1.4), ("roll_*", 1.4)),
        "Lee SJ, Yoo JY, Woo SY et al. (2021) A complete digital workflow for planning, "
        "simulation, and evaluation in orthognathic surgery. J Clin Med 10(17):4000, "
        "doi:10.3390/jcm10174000: planned vs post-operative CT of 24 bimaxillary patients, mean "
        "absolute discrepancies 0.86 mm (advance-setback), 1.00 mm (vertical), 0.61 mm "
        "(left-right), 1.43 deg (pitch), 0.50 deg (roll), 0.58 deg (yaw). The SDs are those "
        "means (a normal error's SD is 1.25 times its mean absolute value, so this reading is "
        "the milder one); 1.4 deg is used for every rotation, roll and yaw included, because "
        "the proximal segments of a BSSO are seated by hand, not by a splint."),
    "landmarks": Preset(
        "landmarks",
        "landmark identification error: SD 1.0 mm on every coordinate of the muscle origins "
        "and insertions, the supports (condyle centres) and the load points",
        (("muscles.*.origin.*", 1.0), ("muscles.*.insertion.*", 1.0),
         ("supports.*.point.*", 1.0), ("loads.*.point.*", 1.0)),
        "Lou L, Lagravere MO, Compton S, Major PW, Flores-Mir C (2007) Accuracy of measurements "
        "and reliability of landmark identification with computed tomography (CT) techniques "
        "in the maxillofacial area: a systematic review. Oral Surg Oral Med Oral Pathol Oral "
        "Radiol Endod 104:402-411: each landmark has its own error pattern, within about "
        "0.5 mm for trained observers in 2-D CT and larger in 3-D; 1 mm per coordinate is a "
        "typical 3-D value. Muscle attachment centroids are areas, not point landmarks: raise "
        "their SD (e.g. --sd 'muscles.*.insertion.*=2') where the attachments were placed from "
        "an atlas."),
    "pcsa": Preset(
        "pcsa",
        "PCSA error: SD 20 % of every muscle's PCSA (changes Fmax = max_stress * PCSA; the "
        "spring criterion's forces do not depend on it)",
        (("muscles.*.pcsa", "20%"),),
        "Weijs WA, Hillen B (1984) Relationship between the physiological cross-section of the "
        "human jaw muscles and their cross-sectional area in computer tomograms. Acta Anat "
        "118:129-138: two cadaver measures of the same PCSA differed by 25 %, CT "
        "cross-sections predicted it with an error of 0.3-1.0 cm^2, and their values were "
        "about 20 % above the literature's."),
}


@dataclass(frozen=True)
class InputSpread:
    """One uncertain input.

    Attributes
    ----------
    name : str
        Plan key or model-parameter name.
    nominal : float
        Its value at the point (plan and ``params`` applied), in ``unit``.
    sd : float
        Standard deviation, in ``unit`` (> 0).
    unit : str
    distribution : {"normal", "uniform"}
        Uniform: ``nominal +- sqrt(3) sd``.
    """

    name: str
    nominal: float
    sd: float
    unit: str
    distribution: str = "normal"

    @property
    def bounds(self) -> tuple[float, float]:
        """SALib's description: ``(mean, sd)`` for normal, ``(low, high)`` for uniform."""
        if self.distribution == "uniform":
            h = math.sqrt(3.0) * self.sd
            return (self.nominal - h, self.nominal + h)
        return (self.nominal, self.sd)

    def to_dict(self) -> dict[str, Any]:
        return {"nominal": self.nominal, "sd": self.sd, "unit": self.unit,
                "distribution": self.distribution}


# -- inputs -----------------------------------------------------------------------------------
def _candidates(eq: Equilibrium) -> list[str]:
    """Every name an input may take: the plan keys the model supports, then model parameters."""
    keys = []
    for k in PLAN_KEYS:
        try:
            eq.validate_params([k])
        except PlanError:
            continue
        keys.append(k)
    return keys + list(eq.p_names[eq.n_fixed:])  # (after the plan and pose keys)


def _parse_sd(key: str, value, nominal: float, name: str) -> float:
    text = value.strip() if isinstance(value, str) else value
    relative = isinstance(text, str) and text.endswith("%")
    if relative:
        text = text[:-1].strip()
    try:
        if isinstance(text, bool):
            raise ValueError
        x = float(text)
    except (TypeError, ValueError):
        raise OptionError(f"the SD of {key!r} must be a number (in the parameter's unit) or a "
                          f"percentage such as '10%', got {value!r}") from None
    if not math.isfinite(x):
        raise OptionError(f"the SD of {key!r} must be finite, got {value!r}")
    if x < 0:
        raise OptionError(f"the SD of {key!r} must not be negative, got {value!r}")
    if x == 0:
        raise OptionError(f"the SD of {key!r} is 0: an input without spread is not uncertain; "
                          "leave it out")
    if relative:
        if nominal == 0:
            raise OptionError(f"a relative SD ({value!r}) needs a non-zero nominal value, but "
                              f"{name!r} is 0 at this point; give the SD in "
                              f"{parameter_unit(name)}")
        return abs(nominal) * x / 100.0
    return x


def resolve_inputs(model: str | Path | Model, sd: Mapping[str, float | str] | None = None, *,
                   presets: Sequence[str] = (), distribution: str = "normal",
                   plan: Mapping[str, float] | None = None,
                   params: Mapping[str, float] | None = None) -> tuple[InputSpread, ...]:
    """The uncertain inputs named by presets and ``sd`` (later entries win).

    Parameters
    ----------
    model : str, path or Model
    sd : mapping of key or glob pattern to SD, optional
        SD as a number in the parameter's unit or a string such as ``"10%"`` (relative to the
        nominal value).
    presets : sequence of str
        Names in :data:`PRESETS`, applied first.
    distribution : {"normal", "uniform"}
    plan, params : mapping, optional
        The point (osteotomy plan, model-parameter overrides): nominal values come from it.

    Returns
    -------
    tuple of InputSpread
        In the order of the parameter vector (plan keys, then model parameters).

    Raises
    ------
    PlanError
        An unknown key, a pattern that matches no parameter, a plan key the model cannot apply.
    OptionError
        A negative, zero, non-finite or malformed SD, an unknown preset or distribution, or no
        input at all.
    """
    m = load_model(model)
    eq = equilibrium(m)
    if distribution not in DISTRIBUTIONS:
        raise OptionError(f"unknown distribution {distribution!r}; choose one of "
                          f"{', '.join(DISTRIBUTIONS)}")
    p = eq.parameter_vector(plan, params)
    names = _candidates(eq)
    chosen: dict[str, float] = {}
    for pname in presets:
        if pname not in PRESETS:
            raise OptionError(f"unknown uncertainty preset {pname!r}; presets are "
                              f"{', '.join(PRESETS)}")
        for pattern, value in PRESETS[pname].sd:
            for n in fnmatch.filter(names, pattern):
                chosen[n] = _parse_sd(pattern, value, float(p[eq.index(n)]), n)
    for key, value in (sd or {}).items():
        key = str(key).strip()
        if _GLOB & set(key):
            hits = fnmatch.filter(names, key)
            if not hits:
                raise PlanError(f"the pattern {key!r} matches no parameter of the model; "
                                "parameters are plan keys (" + ", ".join(PLAN_KEYS)
                                + ") and names such as " + ", ".join(names[-3:])
                                + " (see `invstat model NAME` and Model.parameters())")
        else:
            if key in PLAN_KEYS:
                eq.validate_params([key])  # a key whose segment or pivot is missing
            if key not in names:
                close = get_close_matches(key, names, n=3)
                raise PlanError(f"unknown parameter {key!r} for --sd"
                                + (f"; did you mean {', '.join(close)}?" if close else
                                   "; keys are plan keys (" + ", ".join(PLAN_KEYS)
                                   + ") or model-parameter names such as "
                                   + ", ".join(names[-3:])))
            hits = [key]
        for n in hits:
            chosen[n] = _parse_sd(key, value, float(p[eq.index(n)]), n)
    if not chosen:
        raise OptionError("no uncertain input: give at least one --sd KEY=SD or a preset "
                          f"({', '.join(PRESETS)})")
    order = sorted(chosen, key=eq.index)
    return tuple(InputSpread(name=n, nominal=float(p[eq.index(n)]), sd=chosen[n],
                             unit=parameter_unit(n), distribution=distribution) for n in order)


def sample_inputs(inputs: Sequence[InputSpread], n: int, rng: np.random.Generator
                  ) -> np.ndarray:
    """``n`` independent draws of every input.

    Returns
    -------
    (n, len(inputs)) float
        Column ``j`` in the unit of ``inputs[j]``.
    """
    out = np.empty((n, len(inputs)))
    for j, s in enumerate(inputs):
        if s.distribution == "uniform":
            h = math.sqrt(3.0) * s.sd
            out[:, j] = rng.uniform(s.nominal - h, s.nominal + h, n)
        else:
            out[:, j] = s.nominal + s.sd * rng.standard_normal(n)
    return out


def _in_range(names: Sequence[str], X: np.ndarray) -> np.ndarray:
    """(N,) bool: the samples whose every value meets its parameter's rule (the one check of
    parameter values, :mod:`invstat.model.parameters`; e.g. a PCSA must be > 0)."""
    ok = np.ones(X.shape[0], bool)
    for j, name in enumerate(names):
        rule = parameter_rule(name)
        if rule.lower is not None:
            ok &= (X[:, j] > rule.lower) if rule.strict else (X[:, j] >= rule.lower)
    return ok


# -- statistics -------------------------------------------------------------------------------
def _stats(Y: np.ndarray) -> np.ndarray:
    """(..., 5) mean, SD, 2.5 / 50 / 97.5 % quantiles over axis 0 (NaN rows dropped)."""
    Y = np.asarray(Y, float)
    flat = Y.reshape(Y.shape[0], -1)
    out = np.full((flat.shape[1], 5), np.nan)
    for k in range(flat.shape[1]):
        y = flat[:, k]
        y = y[np.isfinite(y)]
        if y.size >= 2:
            out[k] = [y.mean(), y.std(ddof=1), *np.quantile(y, [0.025, 0.5, 0.975])]
    return out.reshape(*Y.shape[1:], 5)


def _normal_stats(mean: np.ndarray, sd: np.ndarray) -> np.ndarray:
    mean = np.asarray(mean, float)
    sd = np.asarray(sd, float)
    return np.stack([mean, sd, mean - Z975 * sd, mean, mean + Z975 * sd], axis=-1)


# -- Sobol ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SobolIndices:
    """First- and total-order Sobol indices with their 95 % confidence half-widths.

    Attributes
    ----------
    S1, ST, S1_conf, ST_conf : (n_outputs, q) float
    samples : (N (q + 2), q) float
        The Saltelli design the function was evaluated on.
    outputs : (N (q + 2), n_outputs) float
    """

    S1: np.ndarray
    ST: np.ndarray
    S1_conf: np.ndarray
    ST_conf: np.ndarray
    samples: np.ndarray
    outputs: np.ndarray

    def independent_rows(self) -> np.ndarray:
        """(2 N,) int: the rows of the design drawn independently (Saltelli's A and B)."""
        q = self.samples.shape[1]
        step = q + 2
        n = self.samples.shape[0] // step
        return np.sort(np.concatenate([np.arange(n) * step, np.arange(n) * step + q + 1]))


def _check_samples(method: str, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise OptionError(f"--samples must be an integer, got {n!r}")
    n = int(n)
    if n < MIN_SAMPLES[method]:
        what = ("base samples N (the solves are N (q + 2))" if method == "sobol"
                else "samples")
        raise OptionError(f"too few samples for {method}: --samples {n} {what}; at least "
                          f"{MIN_SAMPLES[method]} are needed")
    return n


def sobol_indices(func: Callable[[np.ndarray], np.ndarray], inputs: Sequence[InputSpread],
                  n: int, *, seed: int | None = 0) -> SobolIndices:
    """Sobol indices of a vectorised function of independent inputs, by SALib.

    Parameters
    ----------
    func : callable
        ``func(X) -> Y`` with ``X`` of shape (m, q) (columns in ``inputs`` order) and ``Y`` of
        shape (m, n_outputs); rows with any NaN output make that output's indices NaN.
    inputs : sequence of InputSpread
    n : int
        Base sample count ``N`` (at least :data:`MIN_SAMPLES` ``["sobol"]``; rounded up to a
        power of two, which the Sobol sequence needs).
    seed : int, optional

    Returns
    -------
    SobolIndices
    """
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    n = _check_samples("sobol", n)
    n = 1 << (n - 1).bit_length()
    problem = {"num_vars": len(inputs), "names": [s.name for s in inputs],
               "bounds": [list(s.bounds) for s in inputs],
               "dists": ["unif" if s.distribution == "uniform" else "norm" for s in inputs]}
    X = sobol_sample.sample(problem, n, calc_second_order=False, seed=seed)
    Y = np.asarray(func(X), float)
    if Y.ndim == 1:
        Y = Y[:, None]
    k = Y.shape[1]
    q = len(inputs)
    S1, ST, C1, CT = (np.full((k, q), np.nan) for _ in range(4))
    for i in range(k):
        y = Y[:, i]
        if not np.all(np.isfinite(y)) or float(np.var(y)) == 0.0:
            continue
        r = sobol_analyze.analyze(problem, y, calc_second_order=False, conf_level=0.95,
                                  num_resamples=200, seed=seed)
        S1[i], ST[i], C1[i], CT[i] = r["S1"], r["ST"], r["S1_conf"], r["ST_conf"]
    return SobolIndices(S1=S1, ST=ST, S1_conf=C1, ST_conf=CT, samples=X, outputs=Y)


# -- the result -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Uncertainty:
    """The spread of every muscle force and condylar load (immutable).

    Attributes
    ----------
    criterion, method, distribution : str
    plan : mapping of str to float
        The planned point (every plan key).
    inputs : tuple of InputSpread
    muscle_names, support_names : tuple of str
    nominal_forces : (n,) float, N
        The answer at the nominal inputs.
    nominal_loads : (n_supports, 3) float
        :data:`invstat.condylar.QUANTITIES` at the nominal inputs (N, N, deg).
    forces : (n, 5) float
        :data:`STATISTICS` of every muscle force, N.
    loads : (n_supports, 3, 5) float
        :data:`STATISTICS` of every condylar-load quantity.
    load_determinate : (n_supports, 3) bool
        Whether each quantity is statically determinate (or fixed by the criterion); where not,
        its spread is that of the split reported (see :class:`invstat.condylar.CondylarLoad`).
    one_sided : mapping of muscle to tuple of str
        Delta method: muscles whose derivative is one-sided, with the inputs concerned (their
        rows are NaN: the delta method does not hold there).
    contributions : (n, q) float or None
        Delta method: each input's share of the first-order variance of each force.
    load_contributions : (n_supports, 3, q) float or None
    indices : mapping of str to (n_outputs, q) float, or None
        Sobol: ``"S1"``, ``"ST"``, ``"S1_conf"``, ``"ST_conf"``; outputs are the muscles, then
        the supports' compressive loads.
    n_samples, n_failed : int
        Samples drawn and samples that did not give an answer (out of range or not solved).
    input_samples : (N, q) float or None
        Monte Carlo / Sobol: the independent input samples.
    force_samples : (N, n) float or None
        Monte Carlo / Sobol: their solved forces (NaN rows: no answer).
    load_samples : (N, n_supports, 3) float or None
    warnings : tuple of str
        Where the answer does not hold or is incomplete.
    notes : tuple of str
        What to keep in mind when reading it (e.g. the statically indeterminate split).
    """

    criterion: str
    method: str
    distribution: str
    plan: Mapping[str, float]
    inputs: tuple[InputSpread, ...]
    muscle_names: tuple[str, ...]
    support_names: tuple[str, ...]
    nominal_forces: np.ndarray
    nominal_loads: np.ndarray
    forces: np.ndarray
    loads: np.ndarray
    load_determinate: np.ndarray
    one_sided: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    contributions: np.ndarray | None = None
    load_contributions: np.ndarray | None = None
    indices: Mapping[str, np.ndarray] | None = None
    n_samples: int = 0
    n_failed: int = 0
    input_samples: np.ndarray | None = None
    force_samples: np.ndarray | None = None
    load_samples: np.ndarray | None = None
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    def __post_init__(self):
        set_ = object.__setattr__
        for name in ("nominal_forces", "nominal_loads", "forces", "loads", "contributions",
                     "load_contributions", "input_samples", "force_samples", "load_samples"):
            set_(self, name, frozen_array(getattr(self, name)))
        det = np.array(self.load_determinate, bool)
        det.setflags(write=False)
        set_(self, "load_determinate", det)
        set_(self, "plan", MappingProxyType(dict(self.plan)))
        set_(self, "one_sided", MappingProxyType({k: tuple(v) for k, v in
                                                  dict(self.one_sided).items()}))
        if self.indices is not None:
            set_(self, "indices", MappingProxyType({k: frozen_array(v) for k, v in
                                                    self.indices.items()}))
        set_(self, "inputs", tuple(self.inputs))
        set_(self, "warnings", tuple(self.warnings))
        set_(self, "notes", tuple(self.notes))

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.inputs)

    def table(self):
        """Muscles as a ``pandas.DataFrame``: ``nominal`` and :data:`STATISTICS` (N)."""
        import pandas as pd

        df = pd.DataFrame(self.forces, index=list(self.muscle_names), columns=list(STATISTICS))
        df.insert(0, "nominal", self.nominal_forces)
        df.index.name = "muscle"
        return df

    def load_table(self):
        """Condylar loads as a ``pandas.DataFrame``: index (support, quantity); ``nominal``,
        :data:`STATISTICS` and ``determinate``."""
        import pandas as pd

        rows = []
        for i, s in enumerate(self.support_names):
            for k, q in enumerate(QUANTITIES):
                rows.append({"support": s, "quantity": q, "nominal": self.nominal_loads[i, k],
                             **dict(zip(STATISTICS, self.loads[i, k], strict=True)),
                             "determinate": bool(self.load_determinate[i, k])})
        return pd.DataFrame(rows).set_index(["support", "quantity"])

    def indices_table(self):
        """Sobol indices as a long ``pandas.DataFrame`` (output, input) or None."""
        if self.indices is None:
            return None
        import pandas as pd

        outs = list(self.muscle_names) + [f"{s}.compressive" for s in self.support_names]
        rows = []
        for i, o in enumerate(outs):
            for j, name in enumerate(self.input_names):
                rows.append({"output": o, "input": name,
                             **{k: float(v[i, j]) for k, v in self.indices.items()}})
        return pd.DataFrame(rows).set_index(["output", "input"])

    def _entry(self, row: np.ndarray) -> dict[str, float | None]:
        return {k: json_number(v) for k, v in zip(STATISTICS, row, strict=True)}

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``invstat uncertainty --json``::

            {"criterion", "method", "distribution", "plan", "inputs", "samples", "failed",
             "muscles": {name: {"nominal", "mean", "sd", "q025", "q500", "q975"}},
             "condylar_loads": {support: {"nominal", "mean", ..., "q975" (compressive load),
                                          "determinate", "magnitude": {...}, "angle_deg": {...}}},
             "indices": {muscle: {input: {"S1", "ST", "S1_conf", "ST_conf"}}}   (sobol only)
             "condylar_load_indices": {support: {...}}                            (sobol only)
             "one_sided": {muscle: [inputs]}, "warnings": [...], "notes": [...]}

        ``null`` where a number is undefined (a one-sided derivative under the delta method).
        """
        muscles: dict[str, Any] = {}
        for i, name in enumerate(self.muscle_names):
            entry: dict[str, Any] = {"nominal": json_number(self.nominal_forces[i]),
                                     **self._entry(self.forces[i])}
            if name in self.one_sided:
                entry["one_sided"] = list(self.one_sided[name])
            muscles[name] = entry
        loads: dict[str, Any] = {}
        for i, s in enumerate(self.support_names):
            e: dict[str, Any] = {"quantity": "compressive",
                                 "nominal": json_number(self.nominal_loads[i, 0]),
                                 **self._entry(self.loads[i, 0]),
                                 "determinate": bool(self.load_determinate[i, 0])}
            for k, q in enumerate(QUANTITIES[1:], start=1):
                e[q] = {"nominal": json_number(self.nominal_loads[i, k]),
                        **self._entry(self.loads[i, k]),
                        "determinate": bool(self.load_determinate[i, k])}
            loads[s] = e
        out: dict[str, Any] = {
            "criterion": self.criterion, "method": self.method,
            "distribution": self.distribution, "plan": dict(self.plan),
            "inputs": {s.name: s.to_dict() for s in self.inputs},
            "samples": int(self.n_samples), "failed": int(self.n_failed),
            "muscles": muscles, "condylar_loads": loads,
        }
        if self.indices is not None:
            indices = self.indices

            def idx(i):
                return {name: {k: json_number(v[i, j]) for k, v in indices.items()}
                        for j, name in enumerate(self.input_names)}

            n = len(self.muscle_names)
            out["indices"] = {m: idx(i) for i, m in enumerate(self.muscle_names)}
            out["condylar_load_indices"] = {s: idx(n + i)
                                            for i, s in enumerate(self.support_names)}
        out["one_sided"] = {k: list(v) for k, v in self.one_sided.items()}
        out["warnings"] = list(self.warnings)
        out["notes"] = list(self.notes)
        return out

    def write(self, out: str | Path) -> list[Path]:
        """Write ``uncertainty.json``, ``muscles.csv``, ``condylar_loads.csv`` and
        ``indices.csv`` (Sobol) into the folder ``out`` as one set (an interrupted or failed
        write leaves ``out`` as it was; :func:`invstat.io.output_folder`). The figures are
        :func:`invstat.output.figures.plot_distributions` and
        :func:`~invstat.output.figures.plot_sensitivity_chart`."""
        out = Path(out)
        it = self.indices_table()
        with output_folder(out) as stage:
            paths = [
                write_text_atomic(stage / "uncertainty.json",
                                  json.dumps(self.to_dict(), indent=2) + "\n"),
                write_with(stage / "muscles.csv",
                           lambda p: self.table().to_csv(p, float_format="%.8g")),
                write_with(stage / "condylar_loads.csv",
                           lambda p: self.load_table().to_csv(p, float_format="%.8g")),
            ]
            if it is not None:
                paths.append(write_with(stage / "indices.csv",
                                        lambda p: it.to_csv(p, float_format="%.6g")))
        return [out / p.relative_to(stage) for p in paths]


# -- the methods ------------------------------------------------------------------------------
def _nominal(eq: Equilibrium, crit: Criterion, p) -> tuple[Any, CondylarLoads]:
    eq.check_mechanism(p)
    res = crit.solve(eq, p)
    if not has_solution(res.status) or res.condylar_loads is None:
        raise InvstatError(f"criterion {crit.name!r}: the nominal point did not solve "
                           f"({res.status}): {' '.join(res.message.split())}")
    return res, res.condylar_loads


def _delta(m, crit, eq, p, inputs, plan, params, options, loads: CondylarLoads):
    names = [s.name for s in inputs]
    var = np.array([s.sd for s in inputs]) ** 2
    sens = sensitivity(m, crit, plan=plan, params=names, values=params, hessian="diagonal",
                       options=options)
    warnings = list(sens.warnings)
    J = np.asarray(sens.jacobian, float)
    Hd = np.asarray(sens.hessian_diagonal, float)
    F = np.asarray(sens.forces, float)
    lin = J**2 * var
    sd = np.sqrt(lin.sum(axis=1))
    corr = 0.5 * Hd @ var
    if not np.all(np.isfinite(corr[np.isfinite(sd)])):
        warnings.append("no second-order correction of the mean where the Hessian is "
                        "undefined (first-order mean reported)")
        corr = np.where(np.isfinite(corr), corr, 0.0)
    mean = np.where(np.isfinite(sd), F + corr, np.nan)
    stats = _normal_stats(mean, sd)
    one_sided = {k: tuple(v) for k, v in sens.one_sided_params.items()}
    for i, name in enumerate(sens.muscle_names):
        if sens.one_sided[i] and name not in one_sided:
            one_sided[name] = tuple(names)
    if one_sided:
        warnings.append("the delta method does not hold for " + ", ".join(one_sided)
                        + ": their derivative is one-sided at this point (a muscle at a "
                        "degenerate bound); use method='montecarlo' for them")
    total = lin.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        contrib = np.where(total > 0, lin / total, np.nan)
    cj = condylar_load_jacobian(sens, loads)
    LJ = np.asarray(cj.jacobian, float)  # (s, 3, q)
    LHd = np.asarray(cj.hessian_diagonal, float)
    llin = LJ**2 * var
    lsd = np.sqrt(llin.sum(axis=2))
    lcorr = 0.5 * LHd @ var
    lcorr = np.where(np.isfinite(lcorr), lcorr, 0.0)
    lmean = np.where(np.isfinite(lsd), cj.values + lcorr, np.nan)
    kink = np.isfinite(lsd[:, 2]) & (cj.values[:, 2] < 2.0 * lsd[:, 2])
    if kink.any():
        warnings.append("the delta method does not hold for the angle to the normal of "
                        + ", ".join(s for s, k in zip(loads, kink, strict=True) if k)
                        + ": it is within two SDs of 0 deg (pure compression), where the angle "
                        "is not differentiable; no number is given (use method='montecarlo')")
        lsd[kink, 2] = np.nan
    ltot = llin.sum(axis=2, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        lcontrib = np.where(ltot > 0, llin / ltot, np.nan)
    return dict(forces=stats, loads=_normal_stats(lmean, lsd), one_sided=one_sided,
                contributions=contrib, load_contributions=lcontrib, warnings=warnings)


class _Evaluator:
    """Forces and condylar loads of many input samples through the batch solver."""

    def __init__(self, m, crit, eq, inputs, plan, params, options):
        self.m, self.crit, self.eq = m, crit, eq
        self.names = [s.name for s in inputs]
        self.plan, self.params, self.options = plan, params, options
        self.failed = 0

    def __call__(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(forces (N, n), condylar-load quantities (N, n_supports, 3)); NaN rows for samples
        out of the parameters' range or not solved."""
        import pandas as pd

        N = X.shape[0]
        n, ns = self.eq.n_muscles, len(self.m.supports)
        F = np.full((N, n), np.nan)
        Q = np.full((N, ns, 3), np.nan)
        ok = _in_range(self.names, X)
        if ok.any():
            plans = pd.DataFrame(X[ok], columns=self.names)
            forces, loads, diag = solve_batch(
                self.m, self.crit, plans, plan=self.plan, params=self.params,
                options=self.options, diagnostics=True, outputs=("forces", "condylar_loads"))
            good = np.isin(diag.table["status"].to_numpy(), list(SOLVED))
            Fi = forces.to_numpy(dtype=float, copy=True)
            Fi[~good] = np.nan
            Qi = np.stack([loads.xs(q, axis=1, level="field").to_numpy(dtype=float)
                           for q in QUANTITIES], axis=-1)
            Qi[~good] = np.nan
            F[ok], Q[ok] = Fi, Qi
        self.failed += int(np.sum(~np.all(np.isfinite(F), axis=1)))
        return F, Q


def uncertainty(model: str | Path | Model, criterion: str | Criterion = "spring", *,
                sd: Mapping[str, float | str] | None = None, presets: Sequence[str] = (),
                method: str = "delta", samples: int | None = None, seed: int = 0,
                distribution: str = "normal", plan: Mapping[str, float] | None = None,
                params: Mapping[str, float] | None = None,
                options: Mapping[str, Any] | None = None) -> Uncertainty:
    """Propagate independent input errors to every muscle force and condylar load.

    Parameters
    ----------
    model : str, path or Model
    criterion : str or Criterion, default "spring"
    sd : mapping of key or glob pattern to SD
        E.g. ``{"dtr": 0.9, "muscles.*.pcsa": "10%"}``: plan keys and model-parameter names
        (:meth:`invstat.Model.parameters`); SD in the parameter's unit or relative (``%``).
    presets : sequence of str
        Names in :data:`PRESETS` (applied before ``sd``).
    method : {"delta", "montecarlo", "sobol"}
    samples : int, optional
        Monte Carlo samples (default 10,000) or Sobol base samples ``N`` (default 1024; the
        solves are ``N (q + 2)``).
    seed : int
        Seed of the random draws (``numpy.random.default_rng``) and of SALib.
    distribution : {"normal", "uniform"}
    plan, params : mapping, optional
        The point: osteotomy plan and model-parameter overrides.
    options : mapping, optional
        Criterion options.

    Returns
    -------
    Uncertainty

    Raises
    ------
    PlanError, OptionError
        Bad input (see :func:`resolve_inputs`; too few samples, an unknown method).
    MechanismError, InvstatError
        The nominal point cannot be solved.

    Examples
    --------
    >>> import invstat
    >>> u = invstat.uncertainty("default", "spring", plan={"dtr": 5}, sd={"dtr": 0.9})
    >>> round(float(u.forces[0, 1]), 2)  # SD of superficial_masseter_right, N
    2.2
    """
    if method not in METHODS:
        raise OptionError(f"unknown uncertainty method {method!r}; choose one of "
                          f"{', '.join(METHODS)}")
    m = load_model(model)
    crit = make_criterion(criterion, **dict(options or {}))
    eq = equilibrium(m)
    inputs = resolve_inputs(m, sd, presets=presets, distribution=distribution, plan=plan,
                            params=params)
    p = eq.parameter_vector(plan, params)
    res, loads = _nominal(eq, crit, p)
    q0 = loads.values_array
    det = np.array([[ld.compressive_determinate, ld.determinate, ld.determinate]
                    for ld in loads.values()], bool).reshape(-1, 3)
    common: dict[str, Any] = dict(
        criterion=crit.name, method=method, distribution=distribution, plan=dict(res.plan),
        inputs=inputs, muscle_names=tuple(m.muscles), support_names=tuple(m.supports),
        nominal_forces=np.asarray(res.x), nominal_loads=q0, load_determinate=det)
    warnings: list[str] = []
    notes = (loads.note,) if loads.note and not loads.all_determinate else ()
    if method == "delta":
        d = _delta(m, crit, eq, p, inputs, plan, params, options, loads)
        warnings += d.pop("warnings")
        return Uncertainty(**common, **d, warnings=tuple(warnings), notes=notes)
    n = _check_samples(method, samples if samples is not None else DEFAULT_SAMPLES[method])
    ev = _Evaluator(m, crit, eq, inputs, plan, params, options)
    rng = np.random.default_rng(seed)
    if method == "montecarlo":
        X = sample_inputs(inputs, n, rng)
        F, Q = ev(X)
        si = None
        n_drawn = n
    else:
        cache: dict[str, np.ndarray] = {}

        def func(Xs: np.ndarray) -> np.ndarray:
            Fs, Qs = ev(Xs)
            cache["F"], cache["Q"] = Fs, Qs
            return np.concatenate([Fs, Qs[:, :, 0]], axis=1)

        si = sobol_indices(func, inputs, n, seed=seed)
        rows = si.independent_rows()
        X, F, Q = si.samples[rows], cache["F"][rows], cache["Q"][rows]
        n_drawn = si.samples.shape[0]
        if n != si.samples.shape[0] // (len(inputs) + 2):
            warnings.append(f"Sobol base samples rounded up to a power of two: "
                            f"{si.samples.shape[0] // (len(inputs) + 2)}")
        if not np.all(np.isfinite(si.outputs)):
            warnings.append("some Sobol samples did not solve: the indices of the outputs "
                            "concerned are undefined (NaN)")
    if ev.failed:
        warnings.append(f"{ev.failed} of {n_drawn} samples gave no answer (a parameter out "
                        "of its valid range, e.g. a PCSA <= 0, or a case that did not solve) "
                        "and were left out: the statistics describe the rest")
    indices = None
    if si is not None:
        indices = {"S1": si.S1, "ST": si.ST, "S1_conf": si.S1_conf, "ST_conf": si.ST_conf}
    return Uncertainty(**common, forces=_stats(F), loads=_stats(Q), indices=indices,
                       n_samples=n_drawn, n_failed=ev.failed, input_samples=X, force_samples=F,
                       load_samples=Q, warnings=tuple(warnings), notes=notes)
