"""``invstat show MODEL [--plan K=V] [--pose K=V] [--criterion NAME] --out fig.png``."""

from __future__ import annotations

import argparse
import sys

from invstat.cli.app import (
    add_model_argument,
    add_option_argument,
    add_param_argument,
    add_plan_argument,
    add_pose_argument,
    parse_assignments,
    parse_pose,
)
from invstat.errors import OptionError
from invstat.output.pictures import MAX_DPI, MIN_DPI, render

HELP = ("picture of the model: segments, muscle lines coloured and scaled by force, supports "
        "and bite force in lateral, frontal and top views (pre/post-op overlay with --plan, "
        "closed/open with --pose)")


def configure(p: argparse.ArgumentParser) -> None:
    add_model_argument(p)
    p.add_argument("--criterion", "-c", default="spring",
                   help="criterion for the muscle forces (see `invstat criteria`); default: "
                        "spring")
    add_plan_argument(p)
    add_pose_argument(p)
    add_param_argument(p)
    add_option_argument(p)
    p.add_argument("--out", "-O", required=True,
                   help="output figure: PNG, or SVG / PDF (vector lines and text, the mandible "
                        "one bitmap per view)")
    p.add_argument("--dpi", type=int, default=150,
                   help=f"resolution of a PNG and of the mandible's bitmap, {MIN_DPI} to "
                        f"{MAX_DPI} (default 150)")


def run(args) -> int:
    if not MIN_DPI <= args.dpi <= MAX_DPI:
        raise OptionError(f"--dpi must be a whole number from {MIN_DPI} to {MAX_DPI}, got "
                          f"{args.dpi}")
    if not args.out.lower().endswith((".png", ".svg", ".pdf")):
        raise OptionError(f"--out {args.out!r}: the figure format is chosen by the extension, "
                          f"one of .png, .svg, .pdf")
    plan = parse_assignments(args.plan, "plan", numeric=True)
    params = parse_assignments(args.param, "param", numeric=True)
    options = parse_assignments(args.option, "option")
    render(args.model, plan=plan, criterion=args.criterion, options=options, out=args.out,
           dpi=args.dpi, params=params, pose=parse_pose(args))
    sys.stdout.write(f"wrote {args.out}\n")
    return 0
