"""``invstat solve MODEL [--criterion NAME] [--plan K=V] [--pose K=V] [--param NAME=VALUE]
[--option K=V] [--json]``."""

from __future__ import annotations

import argparse
import json
import sys

from invstat.api import solve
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
from invstat.model.model import load_model
from invstat.output.console import make_console, print_result
from invstat.statics.equilibrium import equilibrium
from invstat.status import EXIT_CODES

HELP = "muscle forces and joint reactions that balance the model's loads under a criterion"


def configure(p: argparse.ArgumentParser) -> None:
    add_model_argument(p)
    p.add_argument("--criterion", "-c", default="spring",
                   help="registered criterion (see `invstat criteria`); default: spring")
    add_plan_argument(p)
    add_pose_argument(p)
    add_param_argument(p)
    add_option_argument(p)
    p.add_argument("--json", action="store_true", help="print the JSON output contract")
    add_width_argument(p)


def run(args) -> int:
    plan = parse_assignments(args.plan, "plan", numeric=True)
    params = parse_assignments(args.param, "param", numeric=True)
    options = parse_assignments(args.option, "option")
    model = load_model(args.model)  # once: a note on which model was loaded comes once
    res = solve(model, args.criterion, plan=plan, params=params, options=options,
                pose=parse_pose(args))
    if args.json:
        sys.stdout.write(json.dumps(res.to_dict(), indent=2) + "\n")
    else:
        fmax = None
        if params:  # Fmax = max_stress * pcsa at the overridden values
            eq = equilibrium(model)
            fmax = eq.numeric(eq.parameter_vector(plan, params).tolist()).fmax
        print_result(res, model, make_console(args.width), fmax=fmax)
    report_warnings(res.warnings)
    code = EXIT_CODES[res.status]
    if code:
        sys.stderr.write(f"invstat: {res.status}: {' '.join(res.message.split())}\n")
    return code
