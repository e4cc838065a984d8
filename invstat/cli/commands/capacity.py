"""``invstat capacity MODEL [--bite SPEC] [--direction X,Y,Z] [--pose K=V] [--plan K=V]
[--force-length] [--json]``: the largest bite the muscles can hold at a pose."""

from __future__ import annotations

import argparse
import json
import sys

from rich.table import Table

from invstat.api import capacity
from invstat.cli.app import (
    add_model_argument,
    add_plan_argument,
    add_pose_argument,
    add_width_argument,
    parse_assignments,
    parse_pose,
    parse_value,
)
from invstat.errors import OptionError
from invstat.output.console import make_console, print_condylar_loads, reaction_table
from invstat.statics.bite import BITES

HELP = ("bite-force capacity: the largest bite along the bite direction that the muscles can "
        "hold within their maximum forces, at a jaw pose (a linear programme)")


def configure(p: argparse.ArgumentParser) -> None:
    add_model_argument(p)
    p.add_argument("--bite", "-b", default="molar_right",
                   help=f"where the bite is: {', '.join(BITES)}, landmark or load names joined "
                        "by + (the force shared between them, e.g. a bolus), or a point "
                        "[x, y, z] (mm); default molar_right")
    p.add_argument("--direction", default=None, metavar="X,Y,Z",
                   help="force on the mandible before the pose (default: the occlusal "
                        "direction, down into the teeth); it turns with the pose")
    add_pose_argument(p)
    add_plan_argument(p)
    p.add_argument("--force-length", action="store_true",
                   help="scale each Fmax by the active force-length curve at the posed muscle "
                        "length (muscles with optimal_length)")
    p.add_argument("--unilateral", default="model", choices=("model", "true", "false"),
                   help="which reactions may only push: as in the model file (default), all "
                        "or none")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_width_argument(p)


def _bite(text: str):
    v = parse_value(text)
    return v if isinstance(v, list) else text


def _direction(text: str | None):
    if text is None:
        return None
    try:
        d = [float(x) for x in text.strip("[]").split(",")]
    except ValueError:
        d = []
    if len(d) != 3:
        raise OptionError(f"--direction takes X,Y,Z (three numbers), got {text!r}")
    return d


def run(args) -> int:
    uni = {"model": "model", "true": True, "false": False}[args.unilateral]
    cap = capacity(args.model, _bite(args.bite), direction=_direction(args.direction),
                   pose=parse_pose(args), plan=parse_assignments(args.plan, "plan",
                                                                 numeric=True),
                   force_length=args.force_length, unilateral=uni)
    if args.json:
        sys.stdout.write(json.dumps(cap.to_dict(), indent=2) + "\n")
    else:
        con = make_console(args.width)
        res = cap.result
        pose = {k: v for k, v in res.pose.items() if v}
        title = (f"bite-force capacity | bite {args.bite} | "
                 + (", ".join(f"{k}={v:g}" for k, v in pose.items()) or "closed"))
        con.print(f"[bold]{title}[/bold]", highlight=False)
        con.print(cap.message, highlight=False)
        t = Table(box=None, header_style="bold")
        for col in ("muscle", "force N", "Fmax N", "F/Fmax"):
            t.add_column(col, justify="left" if col == "muscle" else "right")
        for name, f, fm in zip(res.muscle_names, res.x, cap.fmax, strict=True):
            t.add_row(name, f"{f:9.2f}", f"{fm:9.2f}", f"{f / fm:6.3f}" if fm > 0 else "-")
        con.print(t)
        r = reaction_table(res)
        con.print(r)
        if res.condylar_loads is not None:
            print_condylar_loads(res.condylar_loads, con)
    if cap.status in ("optimal", "unbounded"):
        return 0
    sys.stderr.write(f"invstat: {cap.status}: {cap.message}\n")
    return {"infeasible": 4, "optimal_inaccurate": 6}.get(cap.status, 5)
