"""Solve one model under several criteria and put the answers side by side.

``invstat.compare(model, ["spring", "min_force_squared", ...])`` returns a :class:`Comparison`:
the :class:`invstat.Result` of each criterion, muscle x criterion tables of forces (N) and
activations (F/Fmax), a support x criterion table of reactions (N), and writers for CSVs and
grouped bar charts (matplotlib, Agg backend), all written atomically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from invstat.condylar import QUANTITIES
from invstat.errors import ModelFileError, OptionError
from invstat.io import output_folder, write_text_atomic
from invstat.model.model import Model, load_model
from invstat.output.figures import plot_criteria_results
from invstat.problem.registry import available_criteria, get_criterion, make_criterion
from invstat.result import Result
from invstat.statics.equilibrium import equilibrium

__all__ = ["REACTION_COMPONENTS", "Comparison", "compare", "split_options"]

#: Rows of :attr:`Comparison.reactions` per support: the components (model frame) and |R|.
REACTION_COMPONENTS = ("Rx", "Ry", "Rz", "|R|")


def split_options(criteria: Sequence[str], options: Mapping[str, Any] | None) -> dict[str, dict]:
    """Route options to criteria.

    ``KEY`` goes to every criterion that has an option ``KEY``; ``CRITERION.KEY`` only to that
    criterion.

    Raises
    ------
    OptionError
        For a key that no listed criterion takes, or a ``CRITERION.`` prefix not in the list.
    """
    tables = {c: {o.name for o in get_criterion(c).option_table()} for c in criteria}
    out: dict[str, dict] = {c: {} for c in criteria}
    for key, value in (options or {}).items():
        head, dot, rest = key.partition(".")
        if dot and head in get_all_names():
            if head not in out:
                raise OptionError(f"option {key!r} is for criterion {head!r}, which is not "
                                  f"compared (criteria: {', '.join(criteria)})")
            if rest not in tables[head]:
                raise OptionError(f"criterion {head!r} has no option {rest!r}; its options "
                                  f"are: {', '.join(sorted(tables[head])) or 'none'}")
            out[head][rest] = value
            continue
        takers = [c for c in criteria if key in tables[c]]
        if not takers:
            raise OptionError(f"no compared criterion has an option {key!r} (criteria: "
                              f"{', '.join(criteria)}); see `invstat criteria --options`")
        for c in takers:
            out[c][key] = value
    return out


def get_all_names() -> list[str]:
    return available_criteria()


@dataclass(frozen=True)
class Comparison:
    """The results of one model under several criteria.

    Attributes
    ----------
    model : Model
    results : mapping of criterion name to Result
    skipped : mapping of criterion name to str
        Criteria the model cannot be solved under (e.g. ``spring`` without stiffnesses) and
        why, when ``compare(..., skip_inapplicable=True)``.
    fmax : mapping of muscle name to float, N
        ``max_stress * pcsa`` of every muscle at the solved parameters (``params``
        overrides included); default: the model file's.
    """

    model: Model
    results: Mapping[str, Result]
    skipped: Mapping[str, str] = field(default_factory=dict)
    fmax: Mapping[str, float] = field(default_factory=dict)

    @property
    def forces(self):
        """``pandas.DataFrame``: muscle (rows, model order) x criterion (columns), N; NaN where
        a criterion gave no forces (infeasible, failed)."""
        import pandas as pd

        data = {c: (r.x if np.all(np.isfinite(r.x)) else np.full(len(r.x), np.nan))
                for c, r in self.results.items()}
        df = pd.DataFrame(data, index=list(self.model.muscles))
        df.index.name = "muscle"
        return df

    @property
    def condylar_loads(self):
        """``pandas.DataFrame``: (support, quantity) rows x criterion columns: the compressive
        load along the joint normal (N), the magnitude (N), the angle to the normal (deg) and
        whether each is determinate (``determinate`` rows, bool); NaN where a criterion gave
        no answer. Magnitudes and angles that statics leaves indeterminate depend on each
        criterion's split of the reactions (:mod:`invstat.condylar`)."""
        import pandas as pd

        idx = pd.MultiIndex.from_product(
            [list(self.model.supports), [*QUANTITIES, "determinate"]],
            names=["support", "quantity"])
        data = {}
        for c, r in self.results.items():
            col = []
            for s in self.model.supports:
                ld = None if r.condylar_loads is None else r.condylar_loads[s]
                if ld is None or not np.all(np.isfinite(r.x)):
                    col += [np.nan] * (len(QUANTITIES) + 1)
                else:
                    col += [ld.compressive, ld.magnitude, ld.angle_deg, ld.determinate]
            data[c] = col
        return pd.DataFrame(data, index=idx, dtype=object)

    @property
    def activations(self):
        """``pandas.DataFrame``: activation ``F / Fmax`` (``Fmax = max_stress * pcsa``),
        muscle (rows) x criterion (columns), dimensionless; NaN where a criterion gave no
        forces."""
        fmax = self.fmax or {n: m.fmax for n, m in self.model.muscles.items()}
        df = self.forces.div(np.array([fmax[n] for n in self.forces.index]), axis=0)
        return df

    @property
    def reactions(self):
        """``pandas.DataFrame``: support reactions (force of each support on the mandible,
        model frame, N), rows (``support``, ``component`` in ``Rx, Ry, Rz, |R|``) x criterion
        (columns); NaN where a criterion gave no forces."""
        import pandas as pd

        index = pd.MultiIndex.from_product([list(self.model.supports), REACTION_COMPONENTS],
                                           names=["support", "component"])
        data = {}
        for c, r in self.results.items():
            R = np.asarray(r.reactions, float)
            rows = np.column_stack([R, np.linalg.norm(R, axis=1)])
            data[c] = rows.ravel() if np.all(np.isfinite(r.x)) else np.full(rows.size, np.nan)
        return pd.DataFrame(data, index=index)

    def summary(self):
        """``pandas.DataFrame`` per criterion: status, total force, objective, residual, solver,
        non-unique flag."""
        import pandas as pd

        rows = {c: {"status": r.status, "total_N": float(np.sum(r.x)), "objective": r.fun,
                    "residual": r.residual, "solver": r.solver, "nonunique": r.nonunique,
                    "solve_time_ms": 1e3 * r.solve_time}
                for c, r in self.results.items()}
        return pd.DataFrame(rows).T

    def to_csv(self, path: str | Path) -> Path:
        """Write the force table (N, one column per criterion) as CSV, atomically."""
        return write_text_atomic(path, self.forces.to_csv(float_format="%.6f"))

    def condylar_csv(self, path: str | Path) -> Path:
        """Write :attr:`condylar_loads` (support, quantity x criterion) as CSV, atomically."""
        return write_text_atomic(path, self.condylar_loads.to_csv(float_format="%.6f"))

    def write(self, out: str | Path, name: str = "compare", *, figure: bool = True
              ) -> list[Path]:
        """Write the comparison into the folder ``out`` as one set (a hidden staging folder,
        then all files moved into place together: :func:`invstat.io.output_folder`; an
        interrupted or failed write changes none of them).

        Files: ``NAME.csv`` (forces, N: :meth:`to_csv`), ``NAME_activation.csv`` (F/Fmax),
        ``NAME_reactions.csv`` (support reactions, N), ``NAME_condylar_loads.csv``
        (:attr:`condylar_loads`) and, with ``figure``, ``NAME.png`` (:meth:`plot`).

        Returns
        -------
        list of Path
        """
        out = Path(out)
        with output_folder(out) as stage:
            paths = [self.to_csv(stage / f"{name}.csv"),
                     write_text_atomic(stage / f"{name}_activation.csv",
                                       self.activations.to_csv(float_format="%.6f")),
                     write_text_atomic(stage / f"{name}_reactions.csv",
                                       self.reactions.to_csv(float_format="%.6f")),
                     self.condylar_csv(stage / f"{name}_condylar_loads.csv")]
            if figure:
                paths.append(self.plot(stage / f"{name}.png"))
        return [out / p.relative_to(stage) for p in paths]

    def plot(self, path: str | Path, *, dpi: int = 150) -> Path:
        """Grouped bar charts of forces (N), activations (F/Fmax) and support reactions (N),
        one bar per criterion (a distinct colour and hatch each), as PNG, atomically
        (:func:`invstat.output.figures.plot_criteria_results`)."""
        return plot_criteria_results(self, path, dpi=dpi)


def compare(model: str | Path | Model, criteria: Sequence[str], *,
            plan: Mapping[str, float] | None = None, params: Mapping[str, float] | None = None,
            options: Mapping[str, Any] | None = None,
            skip_inapplicable: bool = False,
            pose: Mapping[str, float] | None = None) -> Comparison:
    """Solve ``model`` under each criterion.

    Parameters
    ----------
    model : str, path or Model
    criteria : sequence of str
        Registered names (see ``invstat criteria``).
    plan, params : mapping, optional
        As in :func:`invstat.solve`.
    options : mapping, optional
        ``KEY`` for every criterion that takes it, ``CRITERION.KEY`` for one (see
        :func:`split_options`).
    skip_inapplicable : bool, default False
        Record a criterion the model file cannot serve (:class:`~invstat.ModelFileError`,
        e.g. a missing stiffness) in :attr:`Comparison.skipped` instead of raising.
    pose : mapping, optional
        Jaw pose (``open``, ``glide``, ``gape``), as in :func:`invstat.solve`.

    Returns
    -------
    Comparison
    """
    criteria = list(dict.fromkeys(criteria))
    if not criteria:
        raise OptionError("compare needs at least one criterion")
    routed = split_options(criteria, options)
    m = load_model(model)
    eq = equilibrium(m)
    p = eq.parameter_vector(plan, params, pose)
    eq.check_mechanism(p)
    results, skipped = {}, {}
    fmax = dict(zip(m.muscles, eq.numeric(p.tolist()).fmax.tolist(), strict=True))
    for c in criteria:
        crit = make_criterion(c, **routed[c])
        try:
            results[c] = crit.solve(eq, p)
        except ModelFileError as exc:
            if not skip_inapplicable:
                raise
            skipped[c] = " ".join(str(exc).split())
    return Comparison(model=m, results=results, skipped=skipped, fmax=fmax)
