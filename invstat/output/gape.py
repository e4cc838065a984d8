"""Figures of the jaw-opening study (:mod:`invstat.studies.gape`), PNG, written atomically.

``capacity.png``: the bite-force capacity against gape (Fmax as given, and scaled by the
force-length curve), absolute and relative to its largest value, with the published plateau
(Paphangkorakit & Osborn 1997) shaded; the temporalis share of the closing force at capacity.
``forces.png``: the forces of the fixed bite by muscle group. ``condylar_loads.png``: the
compressive condylar load of every support.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from invstat.io import write_with
from invstat.studies.gape import CLOSERS, GROUPS, PLATEAU_MM, GapeStudy, muscle_group

__all__ = ["plot_gape"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    def writer(tmp: Path) -> None:
        fig.savefig(tmp, dpi=130, format="png", bbox_inches="tight")

    try:
        return write_with(path, writer)
    finally:
        _pyplot().close(fig)


def _plateau(ax) -> None:
    ax.axvspan(*PLATEAU_MM, color="0.88", zorder=0,
               label=f"published plateau {PLATEAU_MM[0]:g}-{PLATEAU_MM[1]:g} mm\n"
                     "(Paphangkorakit & Osborn 1997)")


def plot_gape(study: GapeStudy, out: str | Path) -> list[Path]:
    """Draw the study's figures into folder ``out``; returns the paths written."""
    plt = _pyplot()
    out = Path(out)
    c = study.capacity
    g = c.index.to_numpy(float)
    head = (f"{study.model.name or 'model'}: {study.bite} bite, supports {study.supports}")
    paths = []

    fig, axs = plt.subplots(1, 3, figsize=(15, 4.2))
    for col, label, style in (("capacity_N", "Fmax as given", "-"),
                              ("capacity_force_length_N", "Fmax x force-length", "--")):
        axs[0].plot(g, c[col], style, marker=".", color="C0", label=label)
        rel = c[col] / np.nanmax(c[col].to_numpy())
        axs[1].plot(g, rel, style, marker=".", color="C0", label=label)
    for ax in axs[:2]:
        _plateau(ax)
        ax.set_xlabel("gape: incisal opening (mm)")
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("bite-force capacity (N)")
    axs[0].set_ylim(bottom=0)
    axs[1].set_ylabel("capacity / its largest value")
    axs[1].set_ylim(0, 1.05)
    axs[0].legend(fontsize=8, loc="lower left")
    for i, group in enumerate(CLOSERS):
        for suffix, style in (("", "-"), ("_force_length", "--")):
            axs[2].plot(g, c[f"{group}_share{suffix}"], style, marker=".", color=f"C{i + 1}",
                        label=group.replace("_", " ") + (" (force-length)" if suffix else ""))
    _plateau(axs[2])
    axs[2].set_xlabel("gape: incisal opening (mm)")
    axs[2].set_ylabel("share of the closing force at capacity")
    axs[2].set_ylim(0, 1)
    axs[2].grid(alpha=0.3)
    axs[2].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"bite-force capacity against jaw opening ({head})")
    fig.tight_layout()
    paths.append(_save(fig, out / "capacity.png"))

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    F = study.forces
    for i, group in enumerate(GROUPS):
        cols = [m for m in F.columns if muscle_group(m) == group]
        if cols:
            ax.plot(g, F[cols].sum(axis=1), marker=".", color=f"C{i}",
                    label=group.replace("_", " "))
    paths.append(_fixed_bite_panel(fig, ax, study, head, "muscle force, both sides (N)",
                                   out / "forces.png"))

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    L = study.condylar_loads
    for i, name in enumerate(study.model.supports):
        ax.plot(g, L[f"{name}.compressive"], marker=".", color=f"C{i}",
                label=f"{name}: compressive (along -n)")
        ax.plot(g, L[f"{name}.magnitude"], ":", color=f"C{i}", label=f"{name}: |R|")
    paths.append(_fixed_bite_panel(fig, ax, study, head, "condylar load (N)",
                                   out / "condylar_loads.png"))
    return paths


def _fixed_bite_panel(fig, ax, study: GapeStudy, head: str, ylabel: str, path: Path) -> Path:
    ax.set_xlabel("gape: incisal opening (mm)")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{study.criterion}: fixed {study.load:g} N bite ({head})", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
