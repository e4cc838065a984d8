"""The jaw-opening study: bite-force capacity, muscle forces and condylar loads against gape.

For every incisal opening ``gape`` of a grid (mm, :mod:`invstat.statics.pose`):

* the bite-force capacity (:func:`invstat.capacity`) at the bite, with and without the
  force-length scaling of ``Fmax`` (muscles with ``optimal_length``), the muscles at their limit
  and the temporalis, masseter and medial pterygoid shares of the closing force at capacity;
* the muscle forces and condylar loads (:mod:`invstat.condylar`: reaction on the mandible
  ``R``; compressive load ``-R . n`` with the joint normal ``n`` of the support, skull-fixed;
  magnitude ``|R|``) of a fixed bite of ``load`` N at the same place under a criterion;
* their Jacobians with respect to the pose (``open`` deg, ``glide`` mm, ``gape`` mm; at gape 0
  the gape derivative is the right-hand one).

``supports="eminence"`` puts the condyles on the eminence (:func:`on_eminence`): they may glide
and the lateral pterygoids and suprahyoids must hold them; ``"model"`` keeps the file's
supports (fixed balls in the bundled models: the condyles are held where the pose puts them).
``docs/jaw-positions.md`` compares the capacity curve with the published plateau.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from invstat.derivatives.sensitivity import sensitivity
from invstat.errors import InvstatError, OptionError
from invstat.io import write_with
from invstat.model.model import Model, load_model
from invstat.problem.capacity import solve_capacity
from invstat.problem.registry import make_criterion
from invstat.statics.bite import make_bite, with_bite
from invstat.statics.equilibrium import equilibrium
from invstat.statics.pose import POSE_KEYS, on_eminence, validate_pose

__all__ = ["PLATEAU_MM", "PLATEAU_SOURCE", "GapeStudy", "muscle_group", "optimal_lengths_at",
           "run_gape"]

#: Incisal separations (mm) between which maximum incisal bite force plateaus.
PLATEAU_MM = (14.0, 28.0)
#: Where :data:`PLATEAU_MM` comes from.
PLATEAU_SOURCE = ("Paphangkorakit J, Osborn JW (1997) Effect of jaw opening on the direction "
                  "and magnitude of human incisal bite forces. J Dent Res 76:561-567")
#: Muscle groups by name prefix, for the shares of the closing force.
GROUPS = {"temporalis": ("anterior_temporalis", "middle_temporalis", "posterior_temporalis"),
          "masseter": ("superficial_masseter", "deep_masseter"),
          "medial_pterygoid": ("medial_pterygoid",),
          "lateral_pterygoid": ("superior_lateral_pterygoid", "inferior_lateral_pterygoid"),
          "suprahyoid": ("anterior_digastric", "anterior_mylohyoid", "posterior_mylohyoid",
                         "geniohyoid")}
CLOSERS = ("temporalis", "masseter", "medial_pterygoid")


def _csv_writer(df: pd.DataFrame) -> Callable[[Path], None]:
    """A writer of ``df`` as CSV (10 significant digits) into a temporary path."""
    def write(tmp: Path) -> None:
        df.to_csv(tmp, float_format="%.10g")
    return write


def muscle_group(name: str) -> str | None:
    """The group of :data:`GROUPS` a muscle name belongs to (by its prefix), or None."""
    for group, prefixes in GROUPS.items():
        if any(name.startswith(p) for p in prefixes):
            return group
    return None


def _shares(names: Sequence[str], F: np.ndarray) -> dict[str, float]:
    """Share of each closer group in the total closing force (NaN without closing force)."""
    groups = [muscle_group(n) for n in names]
    total = float(sum(f for f, g in zip(F, groups, strict=True) if g in CLOSERS))
    return {f"{g}_share": (float(sum(f for f, h in zip(F, groups, strict=True) if h == g))
                           / total if total > 0 else math.nan) for g in CLOSERS}


def optimal_lengths_at(model: Model, gape: float) -> Model:
    """The model with the ``optimal_length`` of every muscle that has one set to its
    muscle-tendon length at ``gape`` (mm): their active force then peaks at that opening.

    Raises
    ------
    PoseError
        A gape the model cannot apply (see :func:`invstat.statics.pose.validate_pose`).
    """
    eq = equilibrium(model)
    s = eq.numeric(eq.parameter_vector(pose={"gape": gape}))
    values = {f"muscles.{n}.optimal_length": float(length)
              for (n, mu), length in zip(model.muscles.items(), s.line_length, strict=True)
              if mu.optimal_length is not None}
    return model.with_parameters(values) if values else model


@dataclass(frozen=True)
class GapeStudy:
    """Results of :func:`run_gape` (immutable; tables indexed by gape, mm).

    Attributes
    ----------
    model : Model
        The model as studied (supports turned to the eminence if asked).
    criterion : str
    bite : str
        The bite spec.
    load : float, N
        The fixed bite of the criterion solves.
    supports : str
        ``"model"`` or ``"eminence"``.
    capacity : pandas.DataFrame
        Per gape: ``open_deg``, ``glide_mm``, ``capacity_N`` (Fmax as given),
        ``capacity_force_length_N`` (Fmax scaled by the force-length curve), ``status``,
        ``limiting`` (muscles at Fmax), the closer-group shares at capacity
        (``temporalis_share``, ...), and the same shares with force-length scaling
        (``..._share_force_length``).
    capacity_forces : pandas.DataFrame
        Muscle forces at the capacity (Fmax as given), N; columns the muscles.
    forces : pandas.DataFrame
        Muscle forces of the fixed bite under the criterion, N.
    condylar_loads : pandas.DataFrame
        Per support: ``SUPPORT.Rx|Ry|Rz`` (N, model frame), ``SUPPORT.compressive`` (N along
        ``-n``), ``SUPPORT.magnitude`` (N).
    jacobian : pandas.DataFrame
        Rows ``(gape, force)`` (muscles, then the reaction components ``SUPPORT.x|y|z`` and the
        compressive condylar loads ``SUPPORT.compressive``), columns ``d/dopen`` (N/deg),
        ``d/dglide`` (N/mm), ``d/dgape`` (N/mm).
    status : pandas.Series
        Status of the criterion solve per gape.
    info : mapping
        Settings and notes.
    """

    model: Model
    criterion: str
    bite: str
    load: float
    supports: str
    capacity: pd.DataFrame
    capacity_forces: pd.DataFrame
    forces: pd.DataFrame
    condylar_loads: pd.DataFrame
    jacobian: pd.DataFrame
    status: pd.Series
    info: Mapping[str, Any] = field(default_factory=dict)

    def relative_capacity(self, force_length: bool = False) -> pd.Series:
        """Capacity divided by its largest value on the grid (the shape of the curve)."""
        c = self.capacity["capacity_force_length_N" if force_length else "capacity_N"]
        return c / float(np.nanmax(c.to_numpy()))

    def summary(self) -> str:
        """A few lines: capacity at the ends of the grid and the published plateau."""
        c = self.capacity
        g0, g1 = float(c.index[0]), float(c.index[-1])
        lines = [f"gape study: {self.model.name or 'model'}, bite {self.bite}, supports "
                 f"{self.supports}, criterion {self.criterion} (fixed bite {self.load:g} N)",
                 f"capacity {c['capacity_N'].iloc[0]:.1f} N at gape {g0:g} mm, "
                 f"{c['capacity_N'].iloc[-1]:.1f} N at {g1:g} mm; with force-length scaling "
                 f"{c['capacity_force_length_N'].iloc[0]:.1f} -> "
                 f"{c['capacity_force_length_N'].iloc[-1]:.1f} N",
                 f"temporalis share at capacity {c['temporalis_share'].iloc[0]:.2f} -> "
                 f"{c['temporalis_share'].iloc[-1]:.2f}",
                 f"published: incisal bite force plateaus between {PLATEAU_MM[0]:g} and "
                 f"{PLATEAU_MM[1]:g} mm ({PLATEAU_SOURCE})"]
        nojac = dict(self.info.get("no_jacobian", {}))
        if nojac:
            g, why = next(iter(nojac.items()))
            lines.append(f"no pose Jacobian at {len(nojac)} gape(s) (NaN in jacobian.csv), "
                         f"e.g. {g:g} mm: {why}")
        bad = self.status[self.status != "optimal"]
        if len(bad):
            lines.append(f"criterion {self.criterion}: not optimal at gape(s) "
                         f"{', '.join(f'{g:g}' for g in bad.index)} ({', '.join(set(bad))})")
        return "\n".join(lines)

    def write(self, out: str | Path) -> list[Path]:
        """Write ``capacity.csv``, ``capacity_forces.csv``, ``forces.csv`` (with the status),
        ``condylar_loads.csv`` and ``jacobian.csv`` into folder ``out`` (atomically); the
        figures are :func:`invstat.output.figures.plot_gape`'s."""
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        written = []
        frames = {"capacity": self.capacity, "capacity_forces": self.capacity_forces,
                  "forces": self.forces.assign(status=self.status),
                  "condylar_loads": self.condylar_loads, "jacobian": self.jacobian}
        for name, df in frames.items():
            written.append(write_with(folder / f"{name}.csv", _csv_writer(df)))
        return written


def run_gape(model: str | Path | Model, criterion: str = "min_max_activation", *,
             gapes: Sequence[float] = tuple(range(0, 41, 2)), bite="incisal",
             load: float = 100.0, supports: str = "model",
             optimal_gape: float | None = None,
             options: Mapping[str, Any] | None = None,
             params: Mapping[str, float] | None = None,
             progress: Callable[[int, int], None] | None = None) -> GapeStudy:
    """Capacity, forces, condylar loads and their pose Jacobians over a gape grid.

    Parameters
    ----------
    model : str, path or Model
        Needs eminence data (``eminence_angle``) and the ``infradentale`` landmark (the
        bundled ``dynjaw24`` has both).
    criterion : str, default "min_max_activation"
        For the fixed bite.
    gapes : sequence of float, mm
        Incisal openings, each at least 0 and at most the model's maximum.
    bite : str or point
        Where the bite is (:func:`invstat.statics.bite.make_bite`), for the capacity and the
        fixed bite.
    load : float, N
        Magnitude of the fixed bite.
    supports : {"model", "eminence"}
        Keep the file's supports, or put the condyles on the eminence.
    optimal_gape : float, optional, mm
        A what-if for the force-length scaling: set the ``optimal_length`` of every muscle that
        has one to its length at this gape (default: the model's own, in ``dynjaw24`` the
        closed-position lengths as in ArtiSynth).
    options : mapping, optional
        Options of the criterion.
    params : mapping, optional
        Model-parameter overrides (names of the model file; the bite's loads are
        ``loads.bite_<i>``).
    progress : callable, optional
        ``progress(done, total)`` after each gape.

    Returns
    -------
    GapeStudy
    """
    if supports not in ("model", "eminence"):
        raise OptionError(f"supports must be 'model' or 'eminence', got {supports!r}")
    if not (isinstance(load, (int, float)) and math.isfinite(load) and load > 0):
        raise OptionError(f"load must be a finite number > 0 (N), got {load!r}")
    m = load_model(model)
    if supports == "eminence":
        m = on_eminence(m)
    if optimal_gape is not None:
        m = optimal_lengths_at(m, float(optimal_gape))
    grid = np.asarray([float(g) for g in gapes], float)
    if grid.size == 0:
        raise OptionError("the gape grid is empty")
    for g in (float(grid.min()), float(grid.max())):
        validate_pose({"gape": g}, m)  # names a negative gape, one past the maximum, NaN
    b = make_bite(m, bite)
    unit = with_bite(m, b, 1.0)
    fixed = with_bite(m, b, float(load))
    eq_cap = equilibrium(unit)
    eq = equilibrium(fixed)
    crit = make_criterion(criterion, **dict(options or {}))
    muscles = list(m.muscles)
    sup = list(m.supports)
    cap_rows, cap_forces, force_rows, cond_rows, jac_rows, status = [], [], [], [], [], []
    no_jacobian: dict[float, str] = {}
    for i, g in enumerate(grid):
        pose = {"gape": float(g)}
        pc = eq_cap.parameter_vector(params=params, pose=pose)
        eq_cap.check_mechanism(pc)
        T = eq_cap.pose_transform(pc)
        row: dict[str, Any] = {"gape": g, "open_deg": T["open_deg"], "glide_mm": T["glide_mm"]}
        for fl, suffix in ((False, ""), (True, "_force_length")):
            c = solve_capacity(eq_cap, pc, force_length=fl)
            row[f"capacity{suffix}_N"] = c.magnitude
            row[f"capacity{suffix}_status"] = c.status
            shares = _shares(muscles, np.asarray(c.result.x))
            row.update({f"{k}{suffix}": v for k, v in shares.items()})
            if not fl:
                row["limiting"] = " ".join(c.limiting)
                cap_forces.append(c.result.x)
        cap_rows.append(row)
        p = eq.parameter_vector(params=params, pose=pose)
        try:
            eq.check_mechanism(p)
            res = crit.solve(eq, p)
            st = res.status
        except InvstatError as exc:  # the criterion cannot serve this opening
            res, st = None, type(exc).__name__
        status.append(st)
        solved = res is not None and st in ("optimal", "optimal_inaccurate")
        F = np.asarray(res.x) if solved else np.full(len(muscles), np.nan)
        force_rows.append(F)
        cond: dict[str, float] = {}
        loads = res.condylar_loads.loads if solved and res.condylar_loads is not None else {}
        for name in sup:
            cl = loads.get(name)
            r = cl.vector if cl is not None else np.full(3, np.nan)
            for a, v in zip("xyz", r, strict=True):
                cond[f"{name}.R{a}"] = float(v)
            cond[f"{name}.compressive"] = cl.compressive if cl is not None else math.nan
            cond[f"{name}.magnitude"] = cl.magnitude if cl is not None else math.nan
        cond_rows.append(cond)
        names = (muscles + [f"{s}.{a}" for s in sup for a in "xyz"]
                 + [f"{s}.compressive" for s in sup])
        J = np.full((len(names), len(POSE_KEYS)), np.nan)
        if solved:
            try:
                s = sensitivity(fixed, crit, params=list(POSE_KEYS), pose=pose,
                                values=dict(params or {}) or None)
                J = np.vstack([s.jacobian, s.reaction_jacobian])
                names = list(s.muscle_names) + list(s.reaction_names)
                cj = s.condylar_load_jacobian
                if cj is not None:  # the compressive condylar loads (invstat.condylar)
                    J = np.vstack([J, cj.jacobian[:, 0, :]])
                    names += [f"{n}.compressive" for n in cj.support_names]
            except InvstatError as exc:  # e.g. spring with pushing-only supports: no closed form
                no_jacobian[float(g)] = " ".join(str(exc).split())
        for name, jrow in zip(names, J, strict=True):
            jac_rows.append({"gape": g, "force": name,
                             **{f"d/d{k}": float(v) for k, v in zip(POSE_KEYS, jrow,
                                                                     strict=True)}})
        if progress is not None:
            progress(i + 1, grid.size)
    index = pd.Index(grid, name="gape")
    capacity = pd.DataFrame(cap_rows).set_index("gape")
    return GapeStudy(
        model=m, criterion=crit.name, bite=b.name, load=float(load), supports=supports,
        capacity=capacity,
        capacity_forces=pd.DataFrame(np.array(cap_forces), index=index, columns=muscles),
        forces=pd.DataFrame(np.array(force_rows), index=index, columns=muscles),
        condylar_loads=pd.DataFrame(cond_rows, index=index),
        jacobian=pd.DataFrame(jac_rows).set_index(["gape", "force"]),
        status=pd.Series(status, index=index, name="status"),
        info={"optimal_gape_mm": optimal_gape, "no_jacobian": no_jacobian,
              "bite_points_mm": [list(x) for x in b.points], "bite_direction": list(b.direction),
              "plateau_mm": PLATEAU_MM, "plateau_source": PLATEAU_SOURCE})
