"""Make every figure the documentation shows (docs/figures/*.png).

    python docs/make_figures.py [--out docs/figures] [--only NAME ...]

One script for all of them, so that a change of the code and the pictures in README.md and
docs/*.md never drift apart (``tests/test_figures.py`` runs it and checks every figure's size
and that it is not blank, and that every image the docs show is made here):

``plan_conventions.png``
    The sign convention of every osteotomy plan key, drawn on the bundled model's own points
    (muscle insertions, condyles, bite point, segment pivots) before (filled) and after (open)
    an exaggerated positive displacement, in the anatomical views. The displacements are
    computed by :func:`invstat.statics.plan.transform_points`, the code the statics use.
``show_default_dtr5.png``
    ``invstat show default --plan dtr=5``: the split mandible after a 5 mm advancement, muscle
    lines coloured and scaled by force (README, docs/mesh.md).
``bsso_sweep.png``
    The BSSO one-at-a-time study of the bundled model under ``spring`` with the paper's
    published Table 3 as markers (docs/paper-reproduction.md).
``compare_default.png``
    ``invstat compare default``: forces, activations and reactions under every criterion of
    the default comparison (docs/criteria.md).
``template_landmarks.png``
    The bundled template mandible with every landmark of the default model's ``[landmarks]``,
    lateral and frontal (docs/personalise.md).
``show_dynjaw24_gape30.png``
    ``invstat show dynjaw24 --pose gape=30``: the 24-muscle jaw opened 30 mm at the incisors over
    the closed mandible (docs/jaw-positions.md).
``gape_capacity.png``
    The incisal bite-force capacity of ``dynjaw24`` against gape, condyles as fixed balls and on
    the eminence, with and without force-length scaling and the what-if of optimal lengths at
    25 mm, beside the published plateau (docs/jaw-positions.md).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

import invstat
from invstat.io import write_with
from invstat.output.labels import LabelSpec, place_labels
from invstat.output.pictures import view_axes
from invstat.statics.plan import transform_points

SHOW = {"dtr": 6.0}  # mm; every rotation is drawn at ROT degrees
ROT = 12.0
#: Axis names of each view (screen right, screen up), for the axis labels (mm).
AXIS_WORDS = {"lateral": ("anterior", "superior"),
              "frontal": ("patient's left", "superior"),
              "top": ("patient's right", "anterior")}
CAPTIONS = {"lateral": "seen from the patient's right",
            "frontal": "seen from the front",
            "top": "seen from above"}
#: One colour per segment in every panel (the hues of ``invstat show``).
COLOURS = {"distal": "tab:blue", "proximal_right": "tab:orange", "proximal_left": "tab:green"}
ABBR = {"superficial_masseter": "SM", "deep_masseter": "DM", "medial_pterygoid": "MP",
        "anterior_temporalis": "AT", "middle_temporalis": "MT", "posterior_temporalis": "PT"}


def segment_points(model, segment):
    """(labels, (n, 3) points) of one segment: pivot, supports, insertions, loads."""
    labels, pts = [], []
    seg = model.segments[segment]
    if seg.pivot is not None:
        labels.append("pivot")
        pts.append(seg.pivot)
    for s in model.supports.values():
        if s.segment == segment:
            labels.append(s.name.replace("condyle_", "condyle "))
            pts.append(s.point)
    for m in model.muscles.values():
        if m.segment == segment:
            base = m.name.rsplit("_", 1)[0]
            labels.append(ABBR.get(base, m.name))
            pts.append(m.insertion)
    for ld in model.loads.values():
        if ld.segment == segment:
            labels.append("bite")
            pts.append(ld.point)
    return labels, np.asarray(pts, float)


def draw(ax, model, plan, segments, view, title):
    """One panel: the segments' points before and after ``plan``; returns the labels to place
    (placed once the figure's layout is final)."""
    right, up, _ = view_axes(model, view)

    def proj(x):
        x = np.atleast_2d(x)
        return np.column_stack([x @ right, x @ up])

    # the skull-fixed origins in light grey, for orientation
    org = proj(np.array([m.origin for m in model.muscles.values()]))
    ax.plot(org[:, 0], org[:, 1], "x", color="0.75", ms=4)
    specs, segs, points = [], [], [tuple(p) for p in org]
    for seg in segments:
        col = COLOURS.get(seg, "0.3")
        labels, pts = segment_points(model, seg)
        moved = transform_points(model, plan, seg, pts)
        a, b = proj(pts), proj(moved)
        ax.plot(a[:, 0], a[:, 1], "o", color=col, ms=5)
        ax.plot(b[:, 0], b[:, 1], "o", mfc="none", color=col, ms=7)
        points += [tuple(p) for p in a] + [tuple(p) for p in b]
        for (x0, y0), (x1, y1) in zip(a, b, strict=True):
            if np.hypot(x1 - x0, y1 - y0) > 0.3:
                ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                            arrowprops={"arrowstyle": "->", "color": col, "lw": 1.2})
                segs.append(((x0, y0), (x1, y1)))
        # points that coincide in this view (a condyle and its pivot) get one label
        groups: dict[tuple, list[str]] = {}
        where = {}
        for (x0, y0), lab in zip(a, labels, strict=True):
            key = (round(x0 / 1.5), round(y0 / 1.5))
            if lab not in groups.setdefault(key, []):
                groups[key].append(lab)
            where.setdefault(key, (x0, y0))
        for key, labs in groups.items():
            specs.append(LabelSpec(" = ".join(labs), where[key],
                                   style={"fontsize": 6.5, "color": col}))
        piv = model.segments[seg].pivot
        if piv is not None and "dtr" not in plan:
            p = proj(piv)[0]
            ax.plot(*p, "k+", ms=10)
    # the bite direction turns with the distal segment
    if "distal" in segments:
        for ld in model.loads.values():
            f0 = np.asarray(ld.direction) / np.linalg.norm(ld.direction)
            x0 = np.asarray(ld.point)
            tip0 = transform_points(model, None, ld.segment, x0 + 15 * f0)[0]
            x1 = transform_points(model, plan, ld.segment, x0)[0]
            tip1 = transform_points(model, plan, ld.segment, x0 + 15 * f0)[0]
            for (s, t), ls in (((x0, tip0), "-"), ((x1, tip1), "--")):
                ps, pt = proj(s)[0], proj(t)[0]
                ax.annotate("", xy=pt, xytext=ps,
                            arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 1.0,
                                        "ls": ls})
                segs.append((tuple(ps), tuple(pt)))
    words = AXIS_WORDS[view]
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(f"{words[0]} (mm); {CAPTIONS[view]}", fontsize=7)
    ax.set_ylabel(f"{words[1]} (mm)", fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.25)
    # room around the points for the labels
    ax.margins(0.18)
    return specs, segs, points


def plan_conventions(path: Path, model_name: str = "default") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = invstat.load_model(model_name)
    panels = [
        ({"dtr": SHOW["dtr"]}, ["distal"], "lateral",
         f"dtr = +{SHOW['dtr']:g} mm: distal segment forward (advancement)"),
        ({"drot": ROT}, ["distal"], "lateral",
         f"drot = +{ROT:g} deg: anterior part up (CCW from the right);\nbite direction (red) "
         "turns with it"),
        ({"pitch_right": ROT}, ["proximal_right"], "lateral",
         f"pitch_right = +{ROT:g} deg: anterior part up"),
        ({"yaw_right": ROT, "yaw_left": ROT}, ["proximal_right", "proximal_left"], "top",
         f"yaw_right = yaw_left = +{ROT:g} deg: anterior part outward"),
        ({"roll_right": ROT, "roll_left": ROT}, ["proximal_right", "proximal_left"], "frontal",
         f"roll_right = roll_left = +{ROT:g} deg: inferior part outward"),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(15, 10))
    jobs = []
    for ax, (plan, segs, view, title) in zip(axes.flat, panels, strict=False):
        jobs.append((ax, *draw(ax, model, plan, segs, view, title)))
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], ls="", marker="x", color="0.75", label="muscle origins (skull)"),
               Line2D([], [], ls="", marker="o", color="0.3", label="before (filled)"),
               Line2D([], [], ls="", marker="o", mfc="none", color="0.3", ms=7,
                      label="after (open)"),
               Line2D([], [], ls="", marker="+", color="k", ms=9, label="pivot of a rotation"),
               Line2D([], [], color="tab:red", label="bite direction: before (solid), after "
                                                    "(dashed)")]
    handles += [Line2D([], [], ls="", marker="o", color=c, label=f"segment {n}")
                for n, c in COLOURS.items()]
    fig.legend(handles=handles, loc="lower right", fontsize=8, bbox_to_anchor=(0.97, 0.08),
               frameon=False)
    info = axes.flat[5]
    info.axis("off")
    info.text(0.0, 1.0, (
        "Osteotomy plan keys (model frame [frame]: anterior A, superior S, left L = S x A)\n\n"
        "x -> pivot + R (x - pivot) + t for every point of the segment;\n"
        "directions (bite, supports) get R only.\n\n"
        "dtr    mm   distal: t = dtr A\n"
        "drot   deg  distal: about -L through the distal pivot\n"
        "pitch  deg  proximal_S: about -L through the condyle\n"
        "yaw    deg  proximal_right: about -S; proximal_left: about +S\n"
        "roll   deg  proximal_right: about -A; proximal_left: about +A\n\n"
        "Points: bundled model (ArtiSynth dynjaw geometry);\n"
        f"filled = preoperative, open = after the displacement\n(rotations drawn at {ROT:g} deg "
        "to be visible; + marks the pivot)."), fontsize=8, va="top", family="monospace",
        transform=info.transAxes)
    fig.suptitle("invstat plan conventions (positive values)", fontsize=12)
    fig.tight_layout()
    fig.canvas.draw()  # final layout: the labels are placed in display space
    for ax, specs, segs, points in jobs:
        place_labels(ax, specs, segments=segs, points=points, pad_pt=1.0)

    def writer(tmp):
        fig.savefig(tmp, dpi=110, format="png")

    try:
        return write_with(path, writer)
    finally:
        plt.close(fig)


def show_default(path: Path) -> Path:
    """``invstat show default --plan dtr=5`` (the README's picture)."""
    import matplotlib.pyplot as plt

    from invstat.output.pictures import render

    fig = render("default", plan={"dtr": 5.0}, out=path, dpi=110)
    plt.close(fig)
    return path


def bsso_sweep(path: Path) -> Path:
    """The spring study's sweep with the paper's Table 3 (the figure of ``sweep.png``)."""
    from invstat.output.figures import plot_sweep
    from invstat.studies.bsso import MUSCLE_NAMES, paper_table3, run_bsso

    study = run_bsso("default", "spring", n_random=0, progress=False)
    return plot_sweep(study.table3, path, title="default model, spring",
                      paper=paper_table3(), muscle_names=MUSCLE_NAMES)


def compare_default(path: Path) -> Path:
    """``invstat compare default`` (the criteria of its default list)."""
    from invstat.cli.commands.compare import DEFAULT
    from invstat.studies.compare import compare

    cmp = compare("default", DEFAULT.split(","), skip_inapplicable=True)
    return cmp.plot(path, dpi=110)


def show_gape(path: Path) -> Path:
    """``invstat show dynjaw24 --pose gape=30``."""
    import matplotlib.pyplot as plt

    from invstat.output.pictures import render

    fig = render("dynjaw24", pose={"gape": 30.0}, out=path, dpi=110)
    plt.close(fig)
    return path


def gape_capacity(path: Path) -> Path:
    """Incisal capacity of dynjaw24 against gape (what ``invstat study gape`` computes)."""
    import matplotlib.pyplot as plt

    from invstat.problem.capacity import solve_capacity
    from invstat.statics.bite import make_bite, with_bite
    from invstat.statics.pose import on_eminence
    from invstat.studies.gape import PLATEAU_MM, optimal_lengths_at

    gapes = np.arange(0.0, 40.1, 2.0)
    base = invstat.load_model("dynjaw24")
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (title, model) in zip(axs, (("condyles as fixed balls", base),
                                        ("condyles on the eminence", on_eminence(base))),
                                  strict=True):
        ax.axvspan(*PLATEAU_MM, color="0.88", zorder=0,
                   label="published plateau (Paphangkorakit & Osborn 1997)")
        cases = (("Fmax as given", model, False, "-"),
                 ("force-length, optimal at closure (ArtiSynth)", model, True, "--"),
                 ("force-length, optimal at 25 mm (what-if)", optimal_lengths_at(model, 25.0),
                  True, ":"))
        for label, m, fl, style in cases:
            eq = invstat.equilibrium(with_bite(m, make_bite(m, "incisal"), 1.0))
            cap = [solve_capacity(eq, eq.parameter_vector(pose={"gape": g}),
                                  force_length=fl).magnitude for g in gapes]
            ax.plot(gapes, cap, style, marker=".", color="C0", label=label)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("gape: incisal opening at infradentale (mm)")
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    axs[0].set_ylabel("incisal bite-force capacity (N)")
    axs[1].legend(fontsize=8, loc="lower left")
    fig.suptitle("dynjaw24: largest incisal bite along the occlusal normal within Fmax")
    fig.tight_layout()

    def writer(tmp: Path) -> None:
        fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight")

    try:
        return write_with(path, writer)
    finally:
        plt.close(fig)


#: Short labels of the landmark picture.
LANDMARK_LABELS = {"condylion": "Cdl", "condyle_centre": "Cc", "coronoid": "Cor", "gonion": "Go",
                   "first_molar": "M1", "pogonion": "Pog", "menton": "Me", "infradentale": "Id"}


def _landmark_label(name: str) -> str:
    for key, short in LANDMARK_LABELS.items():
        if name.startswith(key):
            side = name[len(key):].lstrip("_")
            return short + {"right": " R", "left": " L"}.get(side, "")
    return name


def _landmark_view(ax, mesh, model, right, up, title, only):
    from matplotlib.collections import PolyCollection

    toward = np.cross(right, up)
    facing = mesh.face_normals @ toward > 0
    tri, n = mesh.triangles[facing], mesh.face_normals[facing]
    xy = np.stack([tri @ right, tri @ up], axis=-1)
    order = np.argsort(tri.mean(axis=1) @ toward)
    light = toward + 0.4 * up + 0.2 * right
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.clip(n @ light, 0, 1)
    rgb = np.clip(np.array([0.62, 0.76, 0.90])[None, :] * shade[:, None], 0, 1)
    ax.add_collection(PolyCollection(xy[order], facecolors=rgb[order], edgecolors=rgb[order],
                                     linewidths=0.2, zorder=1))
    for name, p in model.landmarks.items():
        if not only(name):
            continue
        p = np.asarray(p)
        ax.plot(p @ right, p @ up, "o", ms=5, mfc="#d62728", mec="k", mew=0.6, zorder=3)
        ax.annotate(_landmark_label(name), (p @ right, p @ up), xytext=(4, 3),
                    textcoords="offset points", fontsize=7, zorder=4,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                          "alpha": 0.8})
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def template_landmarks(path: Path) -> Path:
    """The template mandible's landmarks (docs/personalise.md)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from invstat.mesh.mesh import load_mesh

    model = invstat.load_model("default")
    mesh = load_mesh(model)
    A, U, L = (np.asarray(v, float) for v in (model.frame.anterior, model.frame.superior,
                                               model.frame.left))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    _landmark_view(axes[0], mesh, model, A, U, "lateral (from the right; anterior to the right)",
                   lambda n: not n.endswith("_left"))
    _landmark_view(axes[1], mesh, model, L, U,
                   "frontal (the subject's right on the left; Cc hidden)",
                   lambda n: not n.startswith("condyle_centre"))
    fig.suptitle("Landmarks of the template mandible (bundled models, ArtiSynth dynjaw CT)",
                 fontsize=10)
    fig.text(0.5, 0.01, "Cdl condylion, Cc condyle centre (inside the head), Cor coronoid tip, "
             "Go gonion, M1 first-molar bite point, Id infradentale, Pog pogonion, Me menton",
             ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 0.96))
    try:
        return write_with(path, lambda p: fig.savefig(p, dpi=130))
    finally:
        plt.close(fig)


#: Every documentation figure: file name -> function(path) -> path.
FIGURES: dict[str, Callable[[Path], Path]] = {
    "plan_conventions.png": plan_conventions,
    "show_default_dtr5.png": show_default,
    "bsso_sweep.png": bsso_sweep,
    "compare_default.png": compare_default,
    "gape_capacity.png": gape_capacity,
    "show_dynjaw24_gape30.png": show_gape,
    "template_landmarks.png": template_landmarks,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "figures"),
                    help="output folder (default docs/figures)")
    ap.add_argument("--only", nargs="+", choices=sorted(FIGURES), metavar="NAME",
                    help=f"make only these ({', '.join(FIGURES)})")
    args = ap.parse_args(argv)
    for name in args.only or FIGURES:
        print(FIGURES[name](Path(args.out) / name))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
