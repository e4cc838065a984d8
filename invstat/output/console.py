"""Readable console output of results (rich tables)."""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.table import Table

from invstat.model.model import Model
from invstat.result import Result
from invstat.text import printable

__all__ = ["FULL_WIDTH", "make_console", "print_condylar_loads", "print_result",
           "reaction_table", "rotation_lines"]

#: Console width (characters) when the output is not a terminal: wide enough that no table is
#: ever shrunk or truncated (rich pads nothing to this width).
FULL_WIDTH = 100_000


def make_console(width: int | None = None, *, stderr: bool = False) -> Console:
    """The console every command prints through.

    Parameters
    ----------
    width : int, optional
        Width in characters (``--width``). Default: the terminal's width on a terminal, and
        :data:`FULL_WIDTH` otherwise, so that a table piped to a file keeps every character
        (no ``superficial_ma…``).
    stderr : bool
        Print to stderr instead of stdout.
    """
    con = Console(soft_wrap=True, width=width, stderr=stderr)
    if width is None and not con.is_terminal:
        con = Console(soft_wrap=True, width=FULL_WIDTH, stderr=stderr)
    return con


def reaction_table(res: Result) -> Table:
    """The support reactions and loads of a result (N, model frame) as one table."""
    r = Table(box=None, header_style="bold")
    for col in ("support", "Rx N", "Ry N", "Rz N", "|R| N"):
        r.add_column(col, justify="left" if col == "support" else "right")
    for name, v in zip(res.support_names, res.reactions, strict=True):
        r.add_row(name, *(f"{x:9.2f}" for x in v), f"{np.linalg.norm(v):9.2f}")
    for name, v in zip(res.load_names, res.load_vectors, strict=True):
        r.add_row(f"load {name}", *(f"{x:9.2f}" for x in v), f"{np.linalg.norm(v):9.2f}")
    return r


def print_result(res: Result, model: Model, console: Console | None = None, *,
                 fmax=None) -> None:
    """Print a :class:`Result` as tables: muscles, reactions, loads, diagnostics.

    Parameters
    ----------
    res : Result
    model : Model
        The model solved (muscle roles, ``Fmax``).
    console : rich Console, optional
        Default :func:`make_console`.
    fmax : (n,) float, N, optional
        ``max_stress * pcsa`` per muscle when parameters were overridden; default the
        model's.
    """
    con = console or make_console()
    fmaxes = (np.asarray(fmax, float) if fmax is not None
              else np.array([model.muscles[n].fmax for n in res.muscle_names]))
    roles = model.muscle_roles()
    plan = {k: v for k, v in res.plan.items() if v}
    pose = {k: v for k, v in res.pose.items() if v}
    title = (f"{printable(model.name or 'model')} | criterion {printable(res.criterion)} | "
             f"status {res.status}")
    if plan:
        title += " | plan " + ", ".join(f"{k}={v:g}" for k, v in plan.items())
    if pose:
        title += " | pose " + ", ".join(f"{k}={v:g}" for k, v in pose.items())
    con.print(title, style="bold", markup=False, highlight=False)
    if res.status in ("infeasible", "solver_error", "iteration_limit"):
        con.print(printable(res.message), markup=False)
        return
    t = Table(box=None, header_style="bold")
    t.add_column("muscle")
    t.add_column("side")
    t.add_column("force N", justify="right")
    t.add_column("F/Fmax", justify="right")
    for name, f, fm in zip(res.muscle_names, res.x, fmaxes, strict=True):
        t.add_row(name, roles[name], f"{f:10.2f}", f"{f / fm:6.3f}")
    t.add_row("total", "", f"{float(np.sum(res.x)):10.2f}", "")
    con.print(t)
    r = reaction_table(res)
    con.print(r)
    if res.condylar_loads is not None:
        print_condylar_loads(res.condylar_loads, con)
    info = res.info
    lines = [f"equilibrium residual {res.residual:.2e} (relative to the load); solver "
             f"{res.solver}, {res.nit} iterations, {res.solve_time * 1e3:.2f} ms"]
    if np_finite(res.fun):
        lines.append(f"objective {res.fun:.6g}")
    lines.extend(rotation_lines(info))
    if res.nonunique:
        lines.append(f"non-unique optimum: {res.message}")
    if res.indeterminate and (res.condylar_loads is None or not res.condylar_loads.note):
        lines.append(res.indeterminate)
    if res.status != "optimal":
        lines.append(f"status {res.status}: {res.message}")
    for w in res.warnings:
        lines.append(f"warning: {w}")
    for ln in lines:
        con.print(printable(ln), highlight=False, markup=False)


def print_condylar_loads(loads, console: Console | None = None) -> None:
    """Print :class:`invstat.CondylarLoads` as a table (compressive load along the joint
    normal, magnitude, angle to the normal, determinacy) and the indeterminacy note."""
    con = console or make_console()
    t = Table(box=None, header_style="bold")
    for col in ("condylar load", "compressive N", "|R| N", "angle deg", "normal",
                "determinate"):
        t.add_column(col, justify="left" if col in ("condylar load", "normal", "determinate")
                     else "right")
    for name, ld in loads.items():
        det = ("yes" if ld.determinate else
               "compressive only" if ld.compressive_determinate else "no")
        ang = f"{ld.angle_deg:8.2f}" if np.isfinite(ld.angle_deg) else "n/a"
        t.add_row(name, f"{ld.compressive:10.2f}", f"{ld.magnitude:9.2f}", ang,
                  "[" + ", ".join(f"{v:.3g}" for v in ld.normal) + "]", det)
    con.print(t, markup=False)
    if loads.note:
        con.print(f"condylar loads: {loads.note}", highlight=False, markup=False)


def rotation_lines(info) -> list[str]:
    """The rigid rotation of a result (``info`` of the spring criterion) in words.

    One convention everywhere (``docs/conventions.md``): the hinge opening is the angle about
    ``info["hinge_axis"]`` (oriented to the patient's left) by the right-hand rule, positive
    when the mouth opens; ``info["rotation_deg"]`` is the same rotation as a vector in the
    model frame; ``finite_rotation_deg`` and ``linear_rotation_deg`` use the same axis and sign.
    """
    lines = []
    if "hinge_opening_deg" in info:
        axis = np.round(np.asarray(info["hinge_axis"], float), 4) + 0.0
        lines.append(f"rigid rotation: hinge opening {info['hinge_opening_deg']:+.2f} deg about "
                     f"axis {axis.tolist()} (oriented to the patient's left; right-hand rule, "
                     "+ = mouth opens)")
    elif "rotation_angle_deg" in info:
        lines.append(f"rigid rotation {info['rotation_angle_deg']:.2f} deg (rotation vector "
                     f"{np.round(info['rotation_deg'], 4).tolist()} deg, model frame)")
    if info.get("finite"):
        lines.append(f"finite rotation: hinge opening {info['finite_rotation_deg']:+.2f} deg "
                     f"about the same axis (linear model {info['linear_rotation_deg']:+.2f} "
                     "deg)")
        muscle = info.get("max_muscle_relative_difference_muscle")
        per = info.get("max_muscle_relative_difference_from_linear")
        text = "forces differ from the linear model by "
        if muscle is not None and per is not None:
            text += f"up to {100 * per:.1f}% of a muscle's own force ({muscle}); "
        largest = 100 * info["max_relative_difference_from_linear"]
        text += f"the largest difference is {largest:.1f}% of the largest linear force"
        lines.append(text)
    return lines


def np_finite(v) -> bool:
    return bool(np.isfinite(v))
