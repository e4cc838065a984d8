"""Pictures of the model: the mandible's segments, muscle lines of action coloured and scaled by
force, supports and the bite force, in three standard views; pre-/post-operative overlay.

The mandible is drawn by a z-buffer (:mod:`invstat.output.raster`): no depth-sorting speckles
where the segments meet, and one embedded bitmap per view in SVG and PDF files (small and
fast). The same depth buffer decides which parts of the muscle lines the bone hides: those are
dashed. Labels are placed clear of each other and of every line (:mod:`invstat.output.labels`).
Works for the generated schematic mandible and any closed triangle mesh (``mesh=``).

matplotlib (Agg backend) is imported inside :func:`render`, so headless runs work and
``import invstat`` stays light. The mesh work goes through :mod:`invstat.mesh`.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from invstat import tolerances as tol
from invstat.api import solve
from invstat.errors import OptionError
from invstat.io import atomic_path
from invstat.mesh import mesh as meshmod
from invstat.model.model import load_model
from invstat.output.labels import LabelSpec, place_labels
from invstat.output.raster import rasterise
from invstat.statics.equilibrium import equilibrium
from invstat.statics.plan import validate_plan
from invstat.statics.pose import validate_pose
from invstat.text import for_figure

#: Resolution limits of a figure (dots per inch): a 16 x 10 inch figure at 1200 dpi is already
#: 19,200 x 12,000 pixels (690 MB of RGBA).
MIN_DPI, MAX_DPI = 10, 1200

__all__ = ["MAX_DPI", "MIN_DPI", "SEGMENT_COLOURS", "VIEWS", "VIEW_TITLES", "render",
           "view_axes"]

#: Face colour of each segment.
SEGMENT_COLOURS = {"distal": "#8fb3d9", "proximal_right": "#e8a07a",
                   "proximal_left": "#9fcf8f"}
#: The three standard views: name -> (screen right, screen up) in anatomical axes
#: (A anterior, U superior, L left); the viewer looks along -(right x up).
VIEWS = {"lateral": ("A", "U"),    # from the right side, anterior to the right
         "frontal": ("L", "U"),    # from the front, the subject's right on the left
         "top": ("-L", "A")}       # from above, anterior up
#: Panel title of each view.
VIEW_TITLES = {"lateral": "lateral (from the right)",
               "frontal": "frontal (subject's right on the left)",
               "top": "top (anterior up)"}
#: Grey of the pre-operative mandible drawn behind the displaced segments.
PREOP_COLOUR = "#b0b0b0"
#: Samples along each muscle line for the visible/hidden test.
LINE_SAMPLES = 240
#: A point of a muscle line this far (mm) behind the surface counts as hidden.
HIDDEN_TOLERANCE_MM = 0.5


def view_axes(model, view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit screen axes of a view in the model frame.

    Returns
    -------
    right, up, toward : (3,) float
        Screen right, screen up and the direction towards the viewer.
    """
    A = np.asarray(model.frame.anterior, float)
    U = np.asarray(model.frame.superior, float)
    L = np.asarray(model.frame.left, float)
    ax = {"A": A, "U": U, "L": L, "-L": -L}
    r, u = (ax[k] for k in VIEWS[view])
    return r, u, np.cross(r, u)


def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """Contiguous runs ``(start, stop, value)`` of a boolean array."""
    edges = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    bounds = [0, *edges.tolist(), len(mask)]
    return [(a, b, bool(mask[a])) for a, b in itertools.pairwise(bounds)]


def _abbreviation(name: str) -> str:
    words = name.split("_")
    if words[-1] in ("right", "left") and len(words) > 1:
        words = words[:-1]
    return "".join(w[0].upper() for w in words if w)


def render(model, *, plan: Mapping[str, float] | None = None, criterion: str = "spring",
           options: Mapping[str, Any] | None = None, out: str | Path | None = None,
           mesh=None, dpi: int = 150, params: Mapping[str, float] | None = None,
           pose: Mapping[str, float] | None = None):
    """Draw the model in the lateral, frontal and top views.

    Parameters
    ----------
    model : Model or str
    plan : mapping, optional
        Osteotomy plan; when given (non-zero), the pre-operative mandible is drawn in grey
        behind the displaced segments, and the muscle lines are the post-operative ones (the
        pre-operative lines dotted grey).
    criterion : str
        Criterion for the muscle forces (:func:`invstat.solve`).
    pose : mapping, optional
        Jaw pose (``open`` deg, ``glide`` mm, ``gape`` mm): the whole mandible (after the plan)
        is drawn in it, with the closed (unposed) mandible in grey behind.
    options : mapping, optional
        Criterion options.
    out : path, optional
        Write the figure here (PNG, SVG or PDF by extension), atomically. In SVG and PDF the
        lines and text are vectors and the mandible one bitmap per view.
    mesh : trimesh.Trimesh, optional
        Mandible surface (closed, mm, model frame); default :func:`invstat.mesh.load_mesh`.
    dpi : int
        Resolution of a PNG, and of the mandible's bitmap in every format, :data:`MIN_DPI`
        to :data:`MAX_DPI`.
    params : mapping, optional
        Model-parameter overrides for the solve (as :func:`invstat.solve`).

    Returns
    -------
    matplotlib.figure.Figure
        Every label is a Text with gid ``"invstat-label"``; the pieces of each muscle line
        are Line2D with gid ``"invstat-muscle:NAME"`` (visible, solid) or
        ``"invstat-hidden:NAME"`` (behind the bone, dashed).

    Raises
    ------
    OptionError
        For a ``dpi`` outside :data:`MIN_DPI`..:data:`MAX_DPI` or an unknown file extension.
    """
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not (
            MIN_DPI <= dpi <= MAX_DPI):
        raise OptionError(f"dpi (--dpi) must be a whole number from {MIN_DPI} to {MAX_DPI}, "
                          f"got {dpi!r}")
    if out is not None and Path(out).suffix.lower() not in (".png", ".svg", ".pdf"):
        raise OptionError(f"cannot write the figure {str(out)!r}: the format is chosen by the "
                          "extension, one of .png, .svg, .pdf (uncompressed)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import colormaps
    from matplotlib.colors import Normalize, to_rgb
    from matplotlib.layout_engine import ConstrainedLayoutEngine
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch


    model = load_model(model)
    values = validate_plan(plan, model)
    posed = validate_pose(pose, model)
    planned = any(v != 0.0 for v in values.values())
    operated = planned or any(v != 0.0 for v in posed.values())
    surface = meshmod.load_mesh(model) if mesh is None else mesh
    segments = meshmod.split_mesh(surface, model)
    post = meshmod.displace(segments, model, values, posed) if operated else segments
    res = solve(model, criterion, plan=values, params=params, options=options, pose=posed)
    res0 = solve(model, criterion, params=params, options=options) if operated else res
    eq = equilibrium(model)
    p_moved = eq.parameter_vector(values, pose=posed)
    forces = res.muscle_forces
    fmax = max(max(abs(f) for f in forces.values()), 1e-9)
    cmap = colormaps["plasma"]
    norm = Normalize(0.0, fmax)

    def moved(seg, p):
        return eq.move_points(p_moved, seg, p)[0] if operated else np.asarray(p, float)

    lines3 = {name: (moved(m.segment, m.insertion), np.asarray(m.origin, float))
              for name, m in model.muscles.items()}
    lines0 = {name: (np.asarray(m.insertion, float), np.asarray(m.origin, float))
              for name, m in model.muscles.items()}
    bites = {}
    for name, ld in model.loads.items():
        p3 = moved(ld.segment, ld.point)
        f3 = np.asarray(res.loads[name], float)
        bites[name] = (p3 - f3 / max(np.linalg.norm(f3), 1e-12) * 35.0, p3, f3)
    supports = [moved(s.segment, s.point) for s in model.supports.values()]
    spec = meshmod.mesh_spec(model) if mesh is None else None
    point_tol = spec.tolerance if spec is not None else tol.MESH_POINT_DISTANCE_MM
    cloud = np.vstack([*(m.vertices for m in post.values()),
                       *(m.vertices for m in segments.values()),
                       *(np.vstack(v) for v in lines3.values()),
                       *(np.vstack(b[:2]) for b in bites.values())])

    fig, axs = plt.subplots(1, 3, figsize=(16.5, 6.6), layout="constrained")
    views = {}
    half = 0.0
    for view in VIEWS:
        right, up, toward = view_axes(model, view)
        xy = np.column_stack([cloud @ right, cloud @ up])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        views[view] = ((lo + hi) / 2, (right, up, toward))
        half = max(half, float(np.max(hi - lo)) / 2 + 8.0)  # one scale in all three views
    width_px = int(np.clip(4.8 * dpi, 200, 2400))  # about the panel's width at dpi
    label_jobs = []
    for ax, view in zip(axs, VIEWS, strict=True):
        centre, (right, up, toward) = views[view]
        extent = (centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half)

        def proj(p, right=right, up=up):
            p = np.asarray(p, float)
            return np.array([p @ right, p @ up])

        if operated:
            grey = rasterise(list(segments.values()), [to_rgb(PREOP_COLOUR)] * len(segments),
                             (right, up, toward), extent, max(width_px // 2, 100))
            ax.imshow(grey.rgba, extent=extent, origin="upper", alpha=0.45, zorder=1,
                      interpolation="none")
        img = rasterise(list(post.values()),
                        [to_rgb(SEGMENT_COLOURS.get(n, "#cccccc")) for n in post],
                        (right, up, toward), extent, width_px)
        ax.imshow(img.rgba, extent=extent, origin="upper", zorder=2,
                  interpolation="none")
        segs2d = []
        for name, (ins, org) in lines3.items():
            if operated:
                i0, o0 = lines0[name]
                ax.plot(*zip(proj(i0), proj(o0), strict=True), color="0.35", lw=0.8, ls=":",
                        zorder=3)
            f = forces[name]
            t = np.linspace(0.0, 1.0, LINE_SAMPLES)
            pts = ins[None, :] + t[:, None] * (org - ins)[None, :]
            xy = np.column_stack([pts @ right, pts @ up])
            # an attachment may sit up to the mesh tolerance inside the bone: near the
            # insertion the line counts as hidden only behind more than that
            along = t * float(np.linalg.norm(org - ins))
            hidden = img.surface_depth(xy) > pts @ toward + HIDDEN_TOLERANCE_MM + np.maximum(
                point_tol - along, 0.0)
            colour = cmap(norm(f))
            lw = 1.0 + 5.0 * abs(f) / fmax
            for a, b, hid in _runs(hidden):
                a0, b0 = max(a - 1, 0), min(b, LINE_SAMPLES - 1)
                seg = xy[[a0, b0]]
                if hid:
                    ln, = ax.plot(seg[:, 0], seg[:, 1], color=colour, lw=max(0.8, 0.6 * lw),
                                  ls=(0, (3.0, 2.0)), zorder=4, solid_capstyle="butt")
                else:
                    ln, = ax.plot(seg[:, 0], seg[:, 1], color=colour, lw=lw,
                                  solid_capstyle="round", zorder=4)
                ln.set_gid(f"invstat-{'hidden' if hid else 'muscle'}:{name}")
            segs2d.append((xy[0], xy[-1]))
            ax.plot(*xy[0], "o", ms=3.5, zorder=5, color="k",
                    mfc="white" if hidden[0] else "k")
        for p in supports:
            ax.plot(*proj(p), marker="^", ms=10, color="k", mec="w", zorder=6)
        for tail, tip, _ in bites.values():
            ax.annotate("", xy=proj(tip), xytext=proj(tail), zorder=7,
                        arrowprops={"arrowstyle": "-|>", "color": "#c00000", "lw": 2.5,
                                    "mutation_scale": 18})
            segs2d.append((proj(tail), proj(tip)))
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_aspect("equal")
        x0, y0 = extent[0] + 4, extent[2] + 4
        ax.plot([x0, x0 + 20], [y0, y0], color="k", lw=2)
        ax.text(x0 + 10, y0 + 2, "20 mm", ha="center", va="bottom", fontsize=8)
        segs2d.append((np.array([x0, y0 + 1]), np.array([x0 + 20, y0 + 5])))
        ax.set_title(VIEW_TITLES[view], fontsize=11)
        ax.set_xticks([])
        ax.set_yticks([])
        for sp in ax.spines.values():
            sp.set_visible(False)
        if view == "lateral":
            label_jobs.append((ax, img, segs2d, proj))
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=axs, shrink=0.7, pad=0.01, aspect=30)
    cb.set_label(f"muscle force (N), criterion {res.criterion}")
    handles: list[Any] = [Patch(color=c, label=n.replace("_", " "))
                          for n, c in SEGMENT_COLOURS.items()]
    handles += [Line2D([], [], marker="^", ls="", color="k", label="condyle support"),
                Line2D([], [], color="#c00000", lw=2.5, label="bite force"),
                Line2D([], [], color="0.2", lw=1.2, ls=(0, (3.0, 2.0)),
                       label="muscle line behind the bone"),
                Line2D([], [], marker="o", ls="", color="k", mfc="white", ms=4,
                       label="insertion behind the bone")]
    if operated:
        handles += [Patch(color=PREOP_COLOUR, alpha=0.5,
                          label="pre-operative" if planned else "closed (unposed)"),
                    Line2D([], [], color="0.35", ls=":", lw=0.8,
                           label="pre-op muscle line" if planned else "closed muscle line")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False,
               fontsize=9)
    plan_txt = ", ".join(f"{k} = {v:g}" for k, v in (*values.items(), *posed.items()) if v) \
        or "pre-operative"
    total0 = sum(res0.muscle_forces.values())
    total = sum(forces.values())
    title = (f"{for_figure(model.name)}: {plan_txt}; total muscle force {total:.0f} N"
             + (f" ({'pre-op' if planned else 'closed'} {total0:.0f} N)" if operated else "")
             + f"; status {res.status}")
    fig.suptitle(title, fontsize=12)
    engine = fig.get_layout_engine()
    assert isinstance(engine, ConstrainedLayoutEngine)
    engine.set(rect=(0, 0.05, 1, 0.95))
    fig.canvas.draw()  # the layout is final: labels are placed in display space
    bite_side = model.bite_side()
    for ax, img, segs2d, proj in label_jobs:
        specs = []
        box = {"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85}
        for name, m in model.muscles.items():  # name and force of the working-side muscles
            if model.side_of(m.insertion) != bite_side:
                continue
            ins, org = lines3[name]
            specs.append(LabelSpec(f"{_abbreviation(name)} {forces[name]:.0f} N", proj(org),
                                   style={"fontsize": 8, "bbox": box}))
        for tail, _, f3 in bites.values():
            specs.append(LabelSpec(f"bite {np.linalg.norm(f3):.0f} N", proj(tail),
                                   style={"fontsize": 9, "color": "#c00000", "bbox": box}))
        points = [proj(p) for p in supports] + [s[0] for s in segs2d]
        place_labels(ax, specs, segments=segs2d, points=points, gid="invstat-label",
                     occupied=img.box_coverage)
    fig.set_layout_engine("none")  # keep the positions the labels were placed for
    if out is not None:
        out = Path(out)
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=dpi, format=out.suffix.lstrip(".") or "png")
    return fig
