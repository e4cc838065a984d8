"""``invstat sensitivity MODEL --criterion NAME --wrt KEY,KEY [--plan K=V] [--param NAME=VALUE]
[--hessian] [--elasticity] [--json] [--out DIR]``: exact d(force)/d(parameter)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rich.table import Table

from invstat.cli.app import (
    add_model_argument,
    add_option_argument,
    add_param_argument,
    add_plan_argument,
    add_pose_argument,
    add_width_argument,
    parse_assignments,
    parse_pose,
)
from invstat.condylar import QUANTITIES
from invstat.derivatives.sensitivity import sensitivity
from invstat.errors import PlanError
from invstat.io import output_folder, write_text_atomic, write_with
from invstat.output.console import make_console

HELP = ("Jacobian (and Hessian) of muscle forces and reactions with respect to plan keys and "
        "model parameters")


def configure(p: argparse.ArgumentParser) -> None:
    add_model_argument(p)
    p.add_argument("--criterion", "-c", default="spring",
                   help="registered criterion (see `invstat criteria`); default: spring")
    p.add_argument("--wrt", "--params", "-p", dest="wrt", default=None, metavar="KEY,KEY",
                   help="comma-separated parameters to differentiate with respect to: plan keys "
                        "(dtr, drot, yaw_right, ...), pose keys (open, glide, gape) and model "
                        "parameters by dotted name (muscles.NAME.insertion.y, "
                        "muscles.NAME.stiffness, loads.NAME.magnitude, ...; every name with its "
                        "unit: `invstat params MODEL`); default: every plan key the model "
                        "supports")
    add_plan_argument(p)
    add_pose_argument(p)
    add_param_argument(p, "--set", what="model-parameter value at the point of "
                                         "differentiation (also --set)")
    add_option_argument(p)
    p.add_argument("--hessian", action="store_true", help="also compute second derivatives")
    p.add_argument("--elasticity", action="store_true",
                   help="also print (and write) the elasticities d ln F / d ln p: percent "
                        "change of each force per percent change of each parameter (undefined "
                        "for a parameter at 0, e.g. a plan key at the preoperative plan)")
    p.add_argument("--json", action="store_true",
                   help='print JSON: {"criterion": ..., "jacobian": {muscle: {param: dF_dp}}, '
                        '"condylar_load_jacobian": {support: {quantity: {param: d}}}, ...}')
    p.add_argument("--out", metavar="DIR",
                   help="write sensitivity.json, jacobian.csv and jacobian.png (heatmap) here "
                        "(and elasticity.csv with --elasticity)")
    add_width_argument(p)


def run(args) -> int:
    plan = parse_assignments(args.plan, "plan", numeric=True)
    values = parse_assignments(args.param, "param", numeric=True)
    options = parse_assignments(args.option, "option")
    params = None
    if args.wrt is not None:
        params = [k.strip() for k in args.wrt.split(",") if k.strip()]
        if not params:
            raise PlanError("--wrt needs at least one name, e.g. --wrt dtr,drot")
        given = [k for k in params if "=" in k]
        if given:
            raise PlanError(f"--wrt names the parameters to differentiate by, without values "
                            f"(got {given[0]!r}); set a value at the point with --param "
                            "NAME=VALUE")
    s = sensitivity(args.model, args.criterion, plan=plan, params=params, values=values,
                    hessian=args.hessian, options=options, pose=parse_pose(args))
    data = s.to_dict(elasticity=args.elasticity)
    if args.out:
        with output_folder(Path(args.out)) as out:  # the files as one set
            write_text_atomic(out / "sensitivity.json", json.dumps(data, indent=2) + "\n")
            write_with(out / "jacobian.csv",
                       lambda tmp: s.table(reactions=True).to_csv(tmp, float_format="%.10g"))
            if args.elasticity:
                write_with(out / "elasticity.csv",
                           lambda tmp: s.elasticity(reactions=True).to_csv(
                               tmp, float_format="%.10g"))
            s.heatmap(out / "jacobian.png")
    if args.json:
        sys.stdout.write(json.dumps(data, indent=2) + "\n")
    else:
        _print(s, args)
    for w in s.warnings:
        sys.stderr.write(f"invstat: warning: {w}\n")
    return 0


def _print(s, args) -> None:
    con = make_console(args.width)
    plan = {k: v for k, v in s.plan.items() if v}
    title = f"d(force)/d(parameter) | criterion {s.criterion} | method {s.method}"
    if plan:
        title += " | plan " + ", ".join(f"{k}={v:g}" for k, v in plan.items())
    pose = {k: v for k, v in s.pose.items() if v}
    if pose:
        title += " | pose " + ", ".join(f"{k}={v:g}" for k, v in pose.items())
    con.print(title, style="bold", highlight=False, markup=False)
    names = list(s.muscle_names) + list(s.reaction_names)
    F = np.concatenate([s.forces, s.reactions])
    flags = list(s.one_sided) + [False] * len(s.reaction_names)
    tables = [("", np.vstack([s.jacobian, s.reaction_jacobian]), s.jacobian_units)]
    if args.elasticity:
        tables.append(("elasticity d ln F / d ln p (% per %; '-' where the parameter or the "
                       "force is 0)", s.elasticity(reactions=True).to_numpy(),
                       ("1",) * len(s.params)))
    for caption, J, units in tables:
        if caption:
            con.print(caption, style="bold", highlight=False, markup=False)
        t = Table(box=None, header_style="bold")
        t.add_column("force")
        t.add_column("F N", justify="right")
        for k, u in zip(s.params, units, strict=True):
            t.add_column(f"{k}\n{u}", justify="right")
        for name, f, row, flag in zip(names, F, J, flags, strict=True):
            cells = [("one-sided" if flag and not np.isfinite(x) else
                      "-" if not np.isfinite(x) else f"{x:.4g}") for x in row]
            t.add_row(name, f"{f:.2f}", *cells)
        con.print(t, markup=False)
    cj = s.condylar_load_jacobian
    if cj is not None:
        t = Table(box=None, header_style="bold")
        t.add_column("condylar load")
        t.add_column("value", justify="right")
        for k, u in zip(s.params, s.units, strict=True):
            t.add_column(f"{k}\nper {u}" if u != "1" else k, justify="right")
        for i, sup in enumerate(cj.support_names):
            for k, q in enumerate(QUANTITIES):
                mark = "" if cj.determinate[i, k] else " *"
                t.add_row(f"{sup} {q}{mark}", f"{cj.values[i, k]:.2f}",
                          *(f"{x:.4g}" if np.isfinite(x) else "-" for x in cj.jacobian[i, k]))
        con.print(t, markup=False)
        if not cj.determinate.all():
            con.print("* condylar-load quantity that statics leaves indeterminate (it depends on "
                      "how the reactions are split between the joints; see `invstat solve`)",
                      highlight=False, markup=False)
    if s.any_one_sided:
        con.print("one-sided: the muscle is at zero force with a zero multiplier; the "
                  "derivative differs on the two sides of this point", highlight=False)
    if args.out:
        con.print(f"written: {args.out}/sensitivity.json, jacobian.csv, jacobian.png"
                  + (", elasticity.csv" if args.elasticity else ""), highlight=False,
                  markup=False)
