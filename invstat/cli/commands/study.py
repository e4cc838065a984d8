"""``invstat study bsso [MODEL] [--criterion NAME|all] [--out DIR] [--n-random N]
[--uncertainty PRESET[,PRESET]] [--quiet]`` and ``invstat study gape MODEL --criterion NAME
--gape 0:40:2 --out DIR [--bite SPEC] [--load N] [--supports model|eminence]
[--optimal-gape MM]``."""

from __future__ import annotations

import argparse
import sys

from rich.table import Table

from invstat.cli.app import (
    add_model_argument,
    add_option_argument,
    add_param_argument,
    add_width_argument,
    parse_assignments,
    parse_value,
)
from invstat.cli.commands.sweep import parse_grid_spec
from invstat.errors import OptionError
from invstat.output.console import make_console
from invstat.output.gape import plot_gape
from invstat.studies.bsso import (
    PAPER_TABLE3_SOURCE,
    compare_criteria,
    paper_table3,
    run_bsso,
)
from invstat.studies.gape import run_gape
from invstat.studies.uncertainty import PRESETS

HELP = ("studies: bsso (the paper's one-at-a-time displacements, Table 3, and superposition) or "
        "gape (bite-force capacity, forces and condylar loads against jaw opening)")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", choices=["bsso", "gape"],
                   help="which study (bsso: the paper's 80 single displacements, 10 + N "
                        "combinations; gape: capacity, forces, condylar loads and their pose "
                        "Jacobians over a gape grid)")
    add_model_argument(p)
    p.add_argument("--criterion", "-c", default="spring",
                   help="registered criterion, or 'all' for every registered criterion "
                        "(the criterion comparison); default: spring")
    add_option_argument(p)
    add_param_argument(p, what="model-parameter value for every case of the study (with "
                               "--criterion all: for every criterion)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write CSV tables and PNG figures into DIR")
    p.add_argument("--n-random", type=int, default=1000, metavar="N",
                   help="random combinations for the superposition error distribution "
                        "(default 1000; 0 skips them)")
    p.add_argument("--seed", type=int, default=2021, help="seed of the random combinations")
    p.add_argument("--interpolation", choices=["cubic", "linear"], default="cubic",
                   help="interpolation of the single-displacement curves (default cubic)")
    p.add_argument("--uncertainty", metavar="PRESET[,PRESET]", default=None,
                   help="add the 95 %% interval of every Table 3 entry under documented input "
                        "errors: plan_execution (dtr 0.9 mm, rotations 1.4 deg; the operated "
                        "state only), landmarks (1 mm), pcsa (20 %%); see docs/uncertainty.md")
    p.add_argument("--uncertainty-method", choices=["delta", "montecarlo"], default="delta",
                   help="how the intervals are found (default delta: exact Jacobians)")
    p.add_argument("--uncertainty-samples", type=int, default=None, metavar="N",
                   help="Monte Carlo samples per entry (default 2000)")
    g = p.add_argument_group("gape study")
    g.add_argument("--gape", default="0:40:2", metavar="START:STOP:STEP",
                   help="incisal openings (mm; START:STOP:STEP or a comma list; default "
                        "0:40:2)")
    g.add_argument("--bite", default="incisal",
                   help="where the bite is: incisal (default), molar_right, molar_left, "
                        "bilateral_molar, landmark or load names joined by +, or [x, y, z]")
    g.add_argument("--load", type=float, default=100.0, metavar="N",
                   help="magnitude of the fixed bite solved under the criterion (default 100)")
    g.add_argument("--supports", choices=["model", "eminence"], default="model",
                   help="model: the file's supports (fixed balls in the bundled models); "
                        "eminence: the condyles on the articular eminence (they glide)")
    g.add_argument("--optimal-gape", type=float, default=None, metavar="MM",
                   help="what-if: each muscle's optimal_length set to its length at this gape "
                        "(force-length scaling)")
    p.add_argument("--no-figures", action="store_true", help="write CSVs only")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bar and no printed summary")
    add_width_argument(p)


def _print_table3(study, console) -> None:
    t = study.table3
    ex = study.extremes()
    paper = paper_table3()
    shown = False
    table = Table(title=f"percentage change vs state 0 ({study.criterion}), extremes per "
                  "displacement; 'paper' rows: the published values", box=None,
                  header_style="bold", title_justify="left")
    table.add_column("displacement")
    table.add_column("source")
    for c in t.columns:
        table.add_column(c, justify="right")
    for key in ex.index:
        sub = t.xs(key, level="parameter")
        for v in (sub.index.min(), sub.index.max()):
            table.add_row(f"{key} {v:+g}", "invstat", *(f"{x:+.2f}" for x in sub.loc[v]))
            if (key, v) in paper.index:
                row = paper.loc[(key, v)]
                table.add_row("", "paper", *(f"{row[c]:+.2f}" if c in row.index else "-"
                                             for c in t.columns))
                shown = True
    console.print(table, markup=False)
    if shown:
        console.print(f"paper: {PAPER_TABLE3_SOURCE}", markup=False, highlight=False)


def _run_gape(args) -> int:
    _, gapes = parse_grid_spec(f"gape={args.gape}")
    options = parse_assignments(args.option, "option")
    params = parse_assignments(args.param, "param", numeric=True)
    bite = parse_value(args.bite)
    study = run_gape(args.model, args.criterion, gapes=[float(g) for g in gapes],
                     bite=bite if isinstance(bite, list) else args.bite, load=args.load,
                     supports=args.supports, optimal_gape=args.optimal_gape,
                     options=options, params=params)
    console = make_console(args.width)
    if args.out:
        study.write(args.out)
        if not args.no_figures:
            plot_gape(study, args.out)
    if not args.quiet:
        t = Table(box=None, header_style="bold", title="bite-force capacity against gape",
                  title_justify="left")
        for col in ("gape mm", "open deg", "glide mm", "capacity N", "force-length N",
                    "temporalis share", f"{study.criterion} status"):
            t.add_column(col, justify="right")
        for gp, row in study.capacity.iterrows():
            t.add_row(f"{gp:g}", f"{row['open_deg']:.2f}", f"{row['glide_mm']:.2f}",
                      f"{row['capacity_N']:.1f}", f"{row['capacity_force_length_N']:.1f}",
                      f"{row['temporalis_share']:.3f}", str(study.status.loc[gp]))
        console.print(t, markup=False)
        console.print(study.summary(), markup=False, highlight=False)
        if args.out:
            console.print(f"written to {args.out}", markup=False, highlight=False)
    bad = study.status[study.status != "optimal"]
    if len(bad):
        sys.stderr.write(f"invstat: warning: {study.criterion} is not optimal at gape(s) "
                         f"{', '.join(f'{g:g}' for g in bad.index)} ({', '.join(set(bad))}); "
                         "their forces are NaN in the tables\n")
    return 0


def run(args) -> int:
    if args.study == "gape":
        return _run_gape(args)
    options = parse_assignments(args.option, "option")
    params = parse_assignments(args.param, "param", numeric=True)
    progress = False if args.quiet else None
    console = make_console(args.width)
    presets = None
    if args.uncertainty:
        presets = [x.strip() for x in args.uncertainty.split(",") if x.strip()]
        unknown = [x for x in presets if x not in PRESETS]
        if unknown or not presets:
            raise OptionError(f"--uncertainty: unknown preset(s) {', '.join(unknown) or '(none)'}"
                              f"; presets are {', '.join(PRESETS)}")
    if args.criterion == "all":
        if options:
            raise OptionError("--option applies to one criterion; drop it with --criterion all")
        if presets:
            raise OptionError("--uncertainty applies to one criterion; drop it with "
                              "--criterion all")
        comp = compare_criteria(args.model, params=params, n_random=args.n_random,
                                seed=args.seed, interpolation=args.interpolation,
                                progress=progress)
        if args.out:
            comp.write(args.out, figures=not args.no_figures)
        if not args.quiet:
            for s in comp.studies.values():
                console.print(s.summary(), markup=False, highlight=False)
            console.print(comp.summary(), markup=False, highlight=False)
            if args.out:
                console.print(f"written to {args.out}", markup=False, highlight=False)
        if not comp.studies:
            sys.stderr.write("invstat: no criterion could run on this model\n")
            return 2
        return 0
    study = run_bsso(args.model, args.criterion, options=options, params=params,
                     n_random=args.n_random, seed=args.seed, interpolation=args.interpolation,
                     progress=progress, uncertainty=presets,
                     uncertainty_method=args.uncertainty_method,
                     uncertainty_samples=args.uncertainty_samples)
    if args.out:
        study.write(args.out, figures=not args.no_figures)
    if not args.quiet:
        _print_table3(study, console)
        console.print(study.summary(), markup=False, highlight=False)
        if args.out:
            console.print(f"written to {args.out}", markup=False, highlight=False)
    return 0
