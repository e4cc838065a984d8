"""Canonical models with known answers, shared by the tests of every criterion.

Frame of the synthetic models: anterior = +y, superior = +z, so left = S x A = -x (the patient's
right is +x). Two ball supports at (+-50, 0, 0) make a hinge about the x axis through the origin.
A muscle with insertion p and unit pull u has the hinge moment arm (p x u) . e with e = +x (the
axis direction invstat chooses: toward the patient's right), positive for a closing muscle.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import invstat
from invstat import Model


def _find_shared() -> Path:
    """The shared/ folder beside the repository (or beside any parent of it)."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "shared" / "reference").is_dir():
            return parent / "shared"
    return Path(__file__).resolve().parents[1].parent / "shared"


SHARED = _find_shared()
ARTISYNTH = SHARED / "data" / "artisynth_dynjaw"
REFERENCE = SHARED / "reference"

#: Table 1 of the paper (N): muscle -> (working, balancing).
TABLE1 = {
    "superficial_masseter": (137.1, 114.2),
    "deep_masseter": (58.8, 49.0),
    "medial_pterygoid": (146.8, 104.9),
    "anterior_temporalis": (115.3, 91.6),
    "middle_temporalis": (63.1, 64.1),
    "posterior_temporalis": (44.6, 29.5),
}
#: Worked stiffness numbers for the bundled geometry (N/mm, docs/mechanics.md): right, left.
WORKED_STIFFNESS = {
    "superficial_masseter": (11.00, 9.16), "deep_masseter": (9.07, 7.56),
    "medial_pterygoid": (20.84, 14.89), "anterior_temporalis": (11.64, 9.25),
    "middle_temporalis": (6.29, 6.39), "posterior_temporalis": (8.25, 5.46),
}
WORKED_BITE_N = 439.3
WORKED_ROTATION_DEG = 21.3

FRAME = {"anterior": [0.0, 1.0, 0.0], "superior": [0.0, 0.0, 1.0]}
HINGE_SUPPORTS = {
    "joint_a": {"segment": "body", "point": [50.0, 0.0, 0.0]},
    "joint_b": {"segment": "body", "point": [-50.0, 0.0, 0.0]},
}


def hinge_dict(muscles: Sequence[dict], *, bite_y: float = 60.0, bite: float = 100.0,
               bite_x: float = 0.0) -> dict:
    """Raw model data: a hinge about x through the origin, vertical bite at (bite_x, bite_y, 0).

    Parameters
    ----------
    muscles : sequence of dict
        Each with ``insertion``, ``origin`` (mm) and optional ``pcsa``, ``stiffness``,
        ``max_stress``, ``name``.
    bite_y : float, mm
        Anterior distance of the bite point from the hinge axis (the bite moment arm).
    bite : float, N
        Bite magnitude; the bite pushes the mandible down (-z).
    """
    ms = {}
    for i, m in enumerate(muscles):
        d = {"segment": "body", "origin": list(m["origin"]), "insertion": list(m["insertion"]),
             "pcsa": m.get("pcsa", 1.0)}
        for key in ("stiffness", "max_stress", "length"):
            if key in m:
                d[key] = m[key]
        ms[m.get("name", f"m{i}")] = d
    # fresh copies: tests may edit the returned data without changing later calls; synthetic
    # levers (1e6 N bites, 1 mm muscles, metres on purpose) are not a human jaw: no
    # plausibility checks (tests/test_plausibility.py checks them on anatomical models)
    return {"name": "hinge", "source": "tests/problems.py", "checks": {"plausibility": False},
            "frame": copy.deepcopy(FRAME),
            "segments": {"body": {}}, "supports": copy.deepcopy(HINGE_SUPPORTS), "muscles": ms,
            "loads": {"bite": {"segment": "body", "point": [bite_x, bite_y, 0.0],
                               "direction": [0.0, 0.0, -1.0], "magnitude": bite}}}


def vertical_muscle(y: float, x: float = 0.0, **kw) -> dict:
    """A muscle pulling straight up (+z) from (x, y, 0): hinge moment arm y."""
    return {"insertion": [x, y, 0.0], "origin": [x, y, 80.0], **kw}


def lever_model(arm: float = 30.0, bite_y: float = 60.0, bite: float = 100.0) -> Model:
    """A planar one-muscle lever: F = bite * bite_y / arm."""
    return invstat.model_from_dict(hinge_dict([vertical_muscle(arm, stiffness=10.0)],
                                              bite_y=bite_y, bite=bite))


#: Several muscles on the hinge, some slanted (moment arm computed by :func:`moment_arms`).
SEVERAL = [
    {"name": "a", "insertion": [20.0, 30.0, 0.0], "origin": [25.0, 20.0, 80.0], "pcsa": 4.0,
     "stiffness": 12.0, "max_stress": 40.0},
    {"name": "b", "insertion": [-20.0, 15.0, -10.0], "origin": [-30.0, 25.0, 70.0], "pcsa": 2.0,
     "stiffness": 7.0, "max_stress": 40.0},
    {"name": "c", "insertion": [10.0, 45.0, 5.0], "origin": [12.0, 40.0, 60.0], "pcsa": 3.0,
     "stiffness": 20.0, "max_stress": 40.0},
    {"name": "d", "insertion": [-15.0, 5.0, 10.0], "origin": [-10.0, -20.0, 75.0], "pcsa": 1.5,
     "stiffness": 5.0, "max_stress": 40.0},
]


def several_model(bite: float = 100.0, **kw) -> Model:
    """Four muscles on a hinge, with hand-checkable moment arms."""
    return invstat.model_from_dict(hinge_dict(SEVERAL, bite=bite, **kw))


def moment_arms(model: Model, axis=(1.0, 0.0, 0.0), point=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Hinge moment arms m_i = e . ((p_i - c) x u_i), mm, computed independently of invstat."""
    e = np.asarray(axis, float)
    c = np.asarray(point, float)
    out = []
    for m in model.muscles.values():
        p, o = np.asarray(m.insertion), np.asarray(m.origin)
        u = (o - p) / np.linalg.norm(o - p)
        out.append(float(e @ np.cross(p - c, u)))
    return np.array(out)


def bite_moment(model: Model, axis=(1.0, 0.0, 0.0), point=(0.0, 0.0, 0.0)) -> float:
    """Moment of the loads about the hinge (N mm), computed independently of invstat."""
    e = np.asarray(axis, float)
    c = np.asarray(point, float)
    return float(sum(e @ np.cross(np.asarray(ld.point) - c, ld.force)
                     for ld in model.loads.values()))


def mirror_model(model: Model, axis: int = 0) -> Model:
    """The mirror image x -> -x (axis 0, the left-right axis of the bundled and synthetic
    models) with right/left names swapped."""
    data = model.to_dict()

    def mir(v):
        v = list(v)
        v[axis] = -v[axis]
        return v

    swap = swap_side

    # the anatomical frame is unchanged when the mirror axis is the left-right axis
    out = {"name": data["name"] + " (mirrored)", "source": data["source"],
           "frame": data["frame"]}
    out["segments"] = {swap(n): ({"pivot": mir(s["pivot"])} if "pivot" in s else {})
                       for n, s in data["segments"].items()}
    out["supports"] = {swap(n): {**s, "segment": swap(s["segment"]), "point": mir(s["point"]),
                                 "directions": [mir(d) for d in s["directions"]],
                                 **({"normal": mir(s["normal"])} if "normal" in s else {})}
                       for n, s in data["supports"].items()}
    out["muscles"] = {swap(n): {**m, "segment": swap(m["segment"]), "origin": mir(m["origin"]),
                                "insertion": mir(m["insertion"])}
                      for n, m in data["muscles"].items()}
    out["loads"] = {swap(n): {**ld, "segment": swap(ld["segment"]), "point": mir(ld["point"]),
                              "direction": mir(ld["direction"])}
                    for n, ld in data["loads"].items()}
    return invstat.model_from_dict(out)


def swap_side(name: str) -> str:
    """``x_right`` <-> ``x_left``."""
    if name.endswith("_right"):
        return name[:-6] + "_left"
    if name.endswith("_left"):
        return name[:-5] + "_right"
    return name


# -- criteria ---------------------------------------------------------------------

def equilibrium_defect(res, model: Model, reactions=None) -> float:
    """|sum of forces and moments on the mandible| of a Result, relative to the load,
    recomputed from the model geometry independently of invstat's statics (unit: 1).

    ``reactions`` ({support: (3,) N}) replaces the result's support reactions."""
    force = np.zeros(3)
    moment = np.zeros(3)
    for name, f in res.muscle_forces.items():
        m = model.muscles[name]
        p, o = np.asarray(m.insertion), np.asarray(m.origin)
        v = f * (o - p) / np.linalg.norm(o - p)
        force += v
        moment += np.cross(p, v) / 100.0
    for name, r in (res.support_reactions if reactions is None else reactions).items():
        force += r
        moment += np.cross(np.asarray(model.supports[name].point), r) / 100.0
    total = 0.0
    for ld in model.loads.values():
        force += ld.force
        moment += np.cross(np.asarray(ld.point), ld.force) / 100.0
        total += float(np.linalg.norm(ld.force))
    return float(np.linalg.norm(np.concatenate([force, moment]))) / max(total, 1.0)


def perturbed_params(model: Model, seed: int, *, mm: float = 2.0, rel: float = 0.1) -> dict:
    """Random model-parameter overrides: muscle origins/insertions moved by N(0, mm) and PCSA
    scaled by U(1 - rel, 1 + rel) (for ``invstat.solve(..., params=...)``)."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, value in model.parameters().items():
        if name.startswith("muscles.") and (".origin." in name or ".insertion." in name):
            out[name] = value + rng.normal(0.0, mm)
        elif name.startswith("muscles.") and name.endswith(".pcsa"):
            out[name] = value * rng.uniform(1 - rel, 1 + rel)
    return out
