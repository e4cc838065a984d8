"""``invstat compare MODEL --criteria a,b,c [--out DIR]``: one model under several criteria."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.markup import escape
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
    report_warnings,
)
from invstat.errors import OptionError
from invstat.output.console import make_console
from invstat.status import EXIT_CODES
from invstat.studies.compare import compare
from invstat.text import printable

HELP = ("solve one model under several criteria: side-by-side tables of forces (N), "
        "activations (F/Fmax) and support reactions (N); CSVs and a bar-chart PNG")

DEFAULT = ("spring,min_force,min_force_squared,min_stress_cubed,polynomial,"
           "min_max_activation,min_energy,min_joint_reaction")


def configure(p: argparse.ArgumentParser) -> None:
    add_model_argument(p)
    p.add_argument("--criteria", default=DEFAULT,
                   help=f"comma-separated registered criteria (default: {DEFAULT})")
    add_plan_argument(p)
    add_pose_argument(p)
    add_param_argument(p)
    add_option_argument(p)
    p.epilog = ("--option KEY=VALUE goes to every compared criterion that has option KEY; "
                "--option CRITERION.KEY=VALUE to that criterion only (e.g. polynomial.p=3)")
    p.add_argument("--out", default=".", metavar="DIR",
                   help="folder for compare.csv (forces), compare_activation.csv, "
                        "compare_reactions.csv, compare_condylar_loads.csv and compare.png "
                        "(default: the current folder)")
    p.add_argument("--name", default="compare",
                   help="base name of the output files (default: compare)")
    p.add_argument("--no-files", action="store_true", help="print the tables only")
    add_width_argument(p)


def _number(v: float, fmt: str) -> str:
    return "-" if v != v else format(v, fmt)


def _table(title: str, df, fmt: str, *, first: str, extra=()):
    t = Table(box=None, header_style="bold", title=title, title_justify="left")
    for name in df.index.names if len(df.index.names) > 1 else [first]:
        t.add_column(name or first)
    for c in df.columns:
        t.add_column(c, justify="right")
    for key, row in df.iterrows():
        keys = key if isinstance(key, tuple) else (key,)
        t.add_row(*map(str, keys), *(_number(v, fmt) for v in row))
    for label, cells in extra:
        t.add_row(label, *([""] * (len(df.index.names) - 1)), *cells)
    return t


def run(args) -> int:
    if not args.no_files and (not args.name or args.name in (".", "..")
                              or any(sep in args.name for sep in ("/", "\\", "\0"))):
        raise OptionError(f"--name {args.name!r}: give a plain base name for the output files "
                          "(no folders: use --out DIR for the folder)")
    criteria = [c.strip() for c in args.criteria.split(",") if c.strip()]
    plan = parse_assignments(args.plan, "plan", numeric=True)
    params = parse_assignments(args.param, "param", numeric=True)
    options = parse_assignments(args.option, "option")
    cmp = compare(args.model, criteria, plan=plan, params=params, options=options,
                  skip_inapplicable=True, pose=parse_pose(args))
    if not cmp.results:
        for c, why in cmp.skipped.items():
            sys.stderr.write(f"invstat: {c}: {why}\n")
        sys.stderr.write("invstat: error: the model cannot be solved under any of the "
                         "criteria\n")
        return 2
    con = make_console(args.width)
    name = escape(printable(cmp.model.name or args.model))  # the title is rich markup
    df = cmp.forces
    status = [r.status + (" (non-unique)" if r.nonunique else "") for r in cmp.results.values()]
    con.print(_table(f"{name}: muscle forces (N) by criterion", df, ".1f", first="muscle",
                     extra=[("total", [_number(v, ".1f") for v in df.sum(skipna=False)]),
                            ("status", status)]), markup=False)
    act = cmp.activations
    con.print(_table("activation F/Fmax (Fmax = max_stress * pcsa; above 1: beyond the "
                     "muscle's capacity)", act, ".3f", first="muscle",
                     extra=[("max", [_number(v, ".3f") for v in act.max(skipna=False)])]),
              markup=False)
    con.print(_table("support reactions on the mandible (N, model frame)", cmp.reactions,
                     ".2f", first="support"), markup=False)
    loads = cmp.condylar_loads
    det = loads.xs("determinate", level="quantity")
    values = loads.drop(index="determinate", level="quantity").astype(float)
    free = sorted({c for c in det.columns for s in det.index if not det.loc[s, c]})
    con.print(_table("condylar loads (compressive N along the joint normal, magnitude N, angle "
                     "to the normal deg)" + (f"; magnitude and angle depend on the split of the "
                     f"indeterminate reactions under {', '.join(free)}" if free else ""),
                     values, ".1f", first="support"), markup=False)
    code = 0
    for c, why in cmp.skipped.items():
        sys.stderr.write(f"invstat: skipped {c}: {why}\n")
    if cmp.skipped and args.criteria != DEFAULT:
        code = 2  # a criterion the user asked for could not run
    for c, r in cmp.results.items():
        report_warnings(r.warnings, prefix=f"{c}: ")
        if r.status != "optimal":
            sys.stderr.write(f"invstat: {c}: {r.status}: {' '.join(r.message.split())}\n")
            code = max(code, EXIT_CODES[r.status])
        elif r.nonunique:
            con.print(f"{c}: {' '.join(r.message.split())}", highlight=False, markup=False)
    if not args.no_files:
        paths = cmp.write(Path(args.out), args.name)
        con.print(printable("wrote " + ", ".join(str(p) for p in paths)), highlight=False,
                  markup=False)
    return code
