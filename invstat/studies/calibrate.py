"""Stiffness calibration as in Pachnicz & Strozyk (2021), Steps I and II.

Step I (forward): apply the target muscle forces ``T_i`` along their lines, hold the bite point
along the bite direction (one more support), solve the statics: the reaction there is the bite
force ``B``.

Step II (inverse): with the bite load set to ``B``, find the stiffnesses such that the spring
model gives ``F = T``. With one rigid-motion degree of freedom (two ball condyles) the hinge
rotation is fixed by one reference muscle of given stiffness (a value, or ``E * PCSA / l``) and
``c_i = T_i / e_i`` with the elongations ``e_i = m_i theta``.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import numpy as np

from invstat.api import solve
from invstat.errors import ModelFileError, OptionError
from invstat.model.model import Model, load_model
from invstat.statics.equilibrium import Equilibrium, equilibrium

__all__ = ["Calibration", "calibrate", "read_targets"]

#: Bundled target tables, usable as ``--targets NAME``.
BUNDLED_TARGETS = {"korioth_hannam_1994": "table1_korioth_hannam_1994.csv",
                   "table1": "table1_korioth_hannam_1994.csv"}


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    stiffness : mapping of muscle name to float, N/mm
    targets : mapping of muscle name to float, N
    bite_force : float, N
        Step I reaction at the bite point along the bite direction.
    rotation_deg : float
        Hinge opening of the Step II spring model under that bite (the "small" rotation).
    elongation_mm : mapping of muscle name to float
        ``T_i / c_i``.
    reference : str
        Reference muscle; ``reference_stiffness`` its stiffness (N/mm).
    reference_stiffness : float
    load : str
        The load used as the bite.
    model : Model
        The input model with the calibrated stiffnesses and the bite magnitude set to
        ``bite_force``.
    check_max_error_N : float
        Largest ``|F_spring - T|`` when the calibrated model is re-solved.
    """

    stiffness: Mapping[str, float]
    targets: Mapping[str, float]
    bite_force: float
    rotation_deg: float
    elongation_mm: Mapping[str, float]
    reference: str
    reference_stiffness: float
    load: str
    model: Model = field(repr=False)
    check_max_error_N: float = math.nan

    def table(self) -> list[dict]:
        """Rows in the layout of the paper's Table 2: muscle, working, balancing (N/mm)."""
        roles = self.model.muscle_roles()
        rows: dict[str, dict] = {}
        for name, c in self.stiffness.items():
            base = _base_name(name)
            rows.setdefault(base, {"muscle": base, "working_N_per_mm": math.nan,
                                   "balancing_N_per_mm": math.nan})
            col = "working_N_per_mm" if roles[name] == "working" else "balancing_N_per_mm"
            rows[base][col] = c
        return list(rows.values())


def _base_name(name: str) -> str:
    for suffix in ("_right", "_left"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def read_targets(source: str | Path | Mapping[str, float], model: Model, *,
                 slack: bool = False) -> dict[str, float]:
    """Target muscle forces ``{muscle name: N}`` from a mapping or a CSV file.

    Two CSV layouts are accepted (``#`` lines are comments):

    * ``muscle,force_N`` with full muscle names;
    * the paper's Table 1 layout ``muscle,working_N,balancing_N`` with names without side
      (``superficial_masseter``), assigned by the bite side (working = bite side).

    ``source`` may also be a bundled table name: ``table1`` / ``korioth_hannam_1994``.
    With ``slack``, a muscle without a target may be one without a stiffness (it is left
    slack, e.g. the jaw openers of ``dynjaw24``).

    Raises
    ------
    ModelFileError
        Unreadable file, unknown muscle, non-positive force, or a muscle without a target (with
        ``slack``: one that has a stiffness).
    """
    if isinstance(source, Mapping):
        targets = {str(k): float(v) for k, v in source.items()}
        label = "<targets>"
    else:
        if str(source) in BUNDLED_TARGETS and not Path(source).is_file():
            text = resources.files("invstat.data").joinpath(
                BUNDLED_TARGETS[str(source)]).read_text("utf-8")
            label = f"<bundled {source}>"
        else:
            label = str(source)
            try:
                text = Path(source).read_text("utf-8-sig")  # a spreadsheet's BOM is fine
            except OSError as exc:
                raise ModelFileError(f"cannot read the targets file: {exc}", file=label) from None
            except UnicodeDecodeError as exc:
                raise ModelFileError(f"the targets file is not UTF-8 text (byte {exc.start}); "
                                     "save it as UTF-8 CSV", file=label) from None
        targets = _parse_targets(text, label, model)
    for name, value in targets.items():
        if name not in model.muscles:
            raise ModelFileError(f"unknown muscle {name!r}; model muscles are "
                                 f"{', '.join(model.muscles)}", file=label, key=name)
        if not (math.isfinite(value) and value > 0):
            raise ModelFileError(f"target force must be a finite number > 0, got {value!r}",
                                 file=label, key=name)
    missing = [n for n in model.muscles if n not in targets
               and not (slack and model.muscles[n].stiffness is None)]
    if missing:
        why = (" (a muscle without a target must have no stiffness: it is then left slack, "
               "carrying no force under spring)" if slack else "")
        raise ModelFileError(f"no target force for {', '.join(missing)}{why}", file=label)
    return targets


def _parse_targets(text: str, label: str, model: Model) -> dict[str, float]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    rows = list(csv.DictReader(io.StringIO("\n".join(lines))))
    if not rows:
        raise ModelFileError("the targets file has no rows", file=label)
    cols = set(rows[0])
    out: dict[str, float] = {}
    try:
        if {"muscle", "force_N"} <= cols:
            for r in rows:
                out[r["muscle"].strip()] = float(r["force_N"])
        elif {"muscle", "working_N", "balancing_N"} <= cols:
            roles = model.muscle_roles()
            by_base: dict[tuple[str, str], str] = {(_base_name(n), roles[n]): n
                                                   for n in model.muscles}
            for r in rows:
                base = r["muscle"].strip()
                for role, col in (("working", "working_N"), ("balancing", "balancing_N")):
                    if (base, role) not in by_base:
                        raise ModelFileError(f"no {role}-side muscle named {base}_<side> in the "
                                             "model", file=label, key=base)
                    out[by_base[(base, role)]] = float(r[col])
        else:
            raise ModelFileError("expected columns 'muscle,force_N' or "
                                 "'muscle,working_N,balancing_N'", file=label)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(f"a force is not a number: {exc}", file=label) from None
    return out


def calibrate(model: str | Path | Model, targets: str | Path | Mapping[str, float], *,
              reference: str | None = None, reference_stiffness: float | None = None,
              youngs_modulus: float | None = None, load: str | None = None) -> Calibration:
    """Calibrate the spring stiffnesses so the spring forces equal ``targets`` (Steps I-II).

    Parameters
    ----------
    model : str, path or Model
    targets : mapping or CSV path or bundled name
        See :func:`read_targets`.
    reference : str, optional
        Reference muscle; default: the working-side superficial masseter if present, else the
        first muscle.
    reference_stiffness : float, optional, N/mm
        Its stiffness. At most one of ``reference_stiffness`` and ``youngs_modulus`` may be
        given; default: the model's own stiffness of the reference muscle, else 11.00 N/mm (the
        paper's value).
    youngs_modulus : float, optional, MPa (N/mm^2)
        Young's modulus E of the reference muscle: ``c_ref = E * PCSA / l`` with PCSA converted
        to mm^2 (``100 * pcsa``) and ``l`` its belly ``length`` (mm), the paper's Eq. (1).
    load : str, optional
        The load to use as the bite (default: the only load, or the largest).

    Returns
    -------
    Calibration

    Raises
    ------
    OptionError
        Bad reference, both stiffness options, or a model with more than one hinge freedom.
    ModelFileError
        Bad targets.
    """
    m = load_model(model)
    T = read_targets(targets, m, slack=True)
    # muscles without a target (and without a stiffness) stay slack: no force, no stiffness
    slack = [n for n in m.muscles if n not in T]
    if len(slack) == len(m.muscles):
        raise ModelFileError("no muscle has a target force", file=str(targets))
    if not m.loads:
        raise OptionError("calibration needs a bite load in [loads]")
    if load is None:
        load = max(m.loads.values(), key=lambda ld: ld.magnitude).name
    elif load not in m.loads:
        raise OptionError(f"unknown load {load!r}; loads are {', '.join(m.loads)}")
    if reference is None:
        roles = m.muscle_roles()
        cands = [n for n in m.muscles if n.startswith("superficial_masseter")
                 and roles[n] == "working"]
        reference = cands[0] if cands else next(iter(m.muscles))
    elif reference not in m.muscles:
        raise OptionError(f"unknown reference muscle {reference!r}; muscles are "
                          f"{', '.join(m.muscles)}")
    if reference_stiffness is not None and youngs_modulus is not None:
        raise OptionError("give reference_stiffness or youngs_modulus, not both")
    ref = m.muscles[reference]
    if youngs_modulus is not None:
        if not (math.isfinite(youngs_modulus) and youngs_modulus > 0):
            raise OptionError(f"youngs_modulus must be a finite number > 0, got {youngs_modulus}")
        c_ref = youngs_modulus * 100.0 * ref.pcsa / ref.belly_length
    elif reference_stiffness is not None:
        if not (math.isfinite(reference_stiffness) and reference_stiffness > 0):
            raise OptionError("reference_stiffness must be a finite number > 0, got "
                              f"{reference_stiffness}")
        c_ref = float(reference_stiffness)
    else:
        c_ref = ref.stiffness if ref.stiffness is not None else 11.00

    names = list(m.muscles)
    Tv = np.array([T.get(n, 0.0) for n in names])
    # Step I: the bite point held along the bite direction as one more support
    eq = equilibrium(m)
    s = eq.numeric(eq.p0)
    ld = m.loads[load]
    d = np.asarray(ld.direction)
    bite_col = np.concatenate([d, np.cross(np.asarray(ld.point) - eq.c0, d) / eq.L])
    other_w = s.w - ld.magnitude * bite_col  # wrench of the other loads
    A = np.column_stack([s.A_R, bite_col])
    rhs = -(s.A_F @ Tv + other_w)
    sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    res = float(np.linalg.norm(A @ sol - rhs)) / max(float(np.linalg.norm(s.A_F @ Tv)), 1.0)
    if res > 1e-9:
        raise OptionError(f"Step I: the supports and a bite along {load!r} cannot balance the "
                          f"target forces (relative residual {res:.2e})")
    B = float(sol[-1])
    if not B > 0:
        raise OptionError(f"Step I: the target forces would pull the mandible off the bite point "
                          f"(bite reaction {B:.4g} N along the load direction); check the load "
                          "direction (it is the force ON the mandible)")

    # Step II: the spring model under the bite B, hinge rotation fixed by the reference muscle
    m2 = m.with_parameters({f"loads.{load}.magnitude": B})
    eq2 = Equilibrium(m2)
    if eq2.k != 1:
        raise OptionError(f"Step II needs exactly one rigid-motion degree of freedom (a hinge, "
                          f"e.g. two ball condyles); the supports leave {eq2.k}")
    s2 = eq2.numeric(eq2.p0)
    g = s2.G[0]
    iref = names.index(reference)
    if abs(g[iref]) < 1e-12:
        raise OptionError(f"reference muscle {reference!r} has no moment arm about the hinge")
    z = -(T[reference] / c_ref) / g[iref]  # elongation e_i = -g_i z
    e = -g * z
    bad = [n for n, ei in zip(names, e, strict=True) if not ei > 0 and n in T]
    if bad:
        raise OptionError(f"Step II: these muscles would be shortened by the bite, so no positive "
                          f"stiffness gives their target force: {', '.join(bad)}")
    c = np.where(Tv > 0, Tv / np.where(e > 0, e, 1.0), 0.0)
    stiff = {n: float(ci) for n, ci in zip(names, c, strict=True) if n in T}
    stiff[reference] = c_ref
    m3 = m2.with_parameters({f"muscles.{n}.stiffness": v for n, v in stiff.items()})
    check = solve(m3, "spring")
    err = float(np.max(np.abs(check.x - Tv)))
    theta = float(check.info.get("hinge_opening_deg", check.info["rotation_angle_deg"]))
    return Calibration(stiffness=MappingProxyType(stiff), targets=MappingProxyType(T),
                       bite_force=B, rotation_deg=theta,
                       elongation_mm=MappingProxyType(dict(zip(names, e.tolist(),
                                                               strict=True))),
                       reference=reference, reference_stiffness=c_ref, load=load, model=m3,
                       check_max_error_N=err)
