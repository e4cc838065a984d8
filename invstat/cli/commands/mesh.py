"""``invstat mesh MODEL [--plan K=V] [--pose K=V] [--out post.stl] [--segments]``: check the
mandible mesh, split it and write the (post-operative, posed) mandible as one closed body, or its
segments."""

from __future__ import annotations

import argparse

from rich.table import Table

from invstat.cli.app import (
    add_model_argument,
    add_plan_argument,
    add_pose_argument,
    add_width_argument,
    parse_assignments,
    parse_pose,
)
from invstat.errors import OptionError
from invstat.mesh import mesh as M
from invstat.model.model import load_model
from invstat.output.console import make_console
from invstat.statics.plan import validate_plan
from invstat.statics.pose import validate_pose
from invstat.text import printable

HELP = ("check the mandible mesh against the model, split it into the BSSO segments, report "
        "overlaps and gaps after a plan and write the (post-operative) mandible (STL, PLY or "
        "OBJ)")


def configure(p: argparse.ArgumentParser) -> None:
    add_model_argument(p)
    add_plan_argument(p)
    add_pose_argument(p)
    p.add_argument("--out", "-O", help="write the mandible to this file: .stl, .ply or .obj; "
                                       "one closed body (without a plan the mesh itself, with "
                                       "a plan the boolean union of the displaced segments)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--segments", action="store_true",
                   help="write the three (displaced) segment bodies instead of one body; they "
                        "touch along the cuts, and the file loads back as a [mesh]")
    g.add_argument("--joined", action="store_true",
                   help="one closed body (the default; kept for older scripts)")
    add_width_argument(p)


def run(args) -> int:
    model = load_model(args.model)
    plan = validate_plan(parse_assignments(args.plan, "plan", numeric=True), model)
    pose = validate_pose(parse_pose(args), model)
    if args.out:  # fail on a bad extension before the work
        ext = args.out.rsplit(".", 1)[-1].lower()
        if ext not in M.MESH_FORMATS:
            raise OptionError(f"--out {args.out!r}: the mesh format is chosen by the "
                              f"extension, one of .stl, .ply, .obj")
    surface = M.load_mesh(model)
    check = M.check_mesh(surface, model)
    segments = M.split_mesh(surface, model)
    console = make_console(args.width)
    spec = M.mesh_spec(model)
    console.print(f"mesh: {printable(spec.path) if spec else 'generated default mesh'}; "
                  f"watertight {check.watertight}; volume {check.volume / 1000:.2f} cm^3; area "
                  f"{check.area / 100:.1f} cm^2", markup=False)
    t = Table(title=f"model points vs. surface (tolerance {check.tolerance:g} mm)")
    for col in ("point", "kind", "segment", "split says", "distance mm", "inside", "ok"):
        t.add_column(col, justify="right" if col.startswith("distance") else "left")
    split_of = dict(zip([n for n, *_ in M.model_points(model)],
                        M.classify_points(model, [p for *_, p in M.model_points(model)]),
                        strict=True)) if check.points else {}
    for p in check.points:
        t.add_row(p.name, p.kind, p.segment, split_of[p.name], f"{p.distance:.2f}",
                  "yes" if p.inside else "no", "yes" if p.ok else "[red]NO[/red]")
    console.print(t)
    moved = M.displace(segments, model, plan, pose)
    t = Table(title="segments")
    for col in ("segment", "volume cm^3", "centroid shift mm"):
        t.add_column(col)
    for name, m in segments.items():
        shift = moved[name].center_mass - m.center_mass
        t.add_row(name, f"{m.volume / 1000:.3f}", f"{float((shift ** 2).sum() ** 0.5):.3f}")
    console.print(t)
    plan_txt = ", ".join(f"{k}={v:g}" for k, v in plan.items() if v) or "zero plan"
    t = Table(title=f"osteotomy surfaces after the plan ({plan_txt})")
    for col in ("pair", "contact mm^2", "gap max mm", "overlap depth mm", "sliding mm",
                "overlap volume mm^3"):
        t.add_column(col)
    for c in M.contact_report(segments, model, plan):
        t.add_row(f"{c.a} / {c.b}", f"{c.contact_area:.1f}", f"{c.gap_max:.2f}",
                  f"{c.overlap_depth_max:.2f}", f"{c.sliding_mean:.2f}",
                  f"{c.overlap_volume:.1f}")
    console.print(t)
    if args.out:
        if args.segments:
            out = moved
        elif any(plan.values()):
            out = M.join(moved)
        else:
            out = surface
        M.export_mesh(out, args.out)
        console.print(f"wrote {printable(args.out)}", markup=False)
    return 0
