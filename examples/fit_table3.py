"""Fit a few named geometry parameters so the spring model reproduces the paper's Table 3.

Gauss-Newton (with Levenberg damping) on the exact Jacobians of :func:`invstat.sensitivity`:
adjust the bite point and the medial pterygoid insertions of the bundled model so that the
percentage force changes under distal-segment translation (``dtr`` = -10 ... 10 mm) match
Pachnicz & Strozyk (2021), Table 3; then, without refitting, compare the fitted model's
distal-rotation (``drot``) rows with the paper's.

The residual of one muscle i at one translation d is ``r = pct_i(d; theta) - pct_i^paper(d)``
with ``pct_i = 100 (F_i(d) / F_i(0) - 1)``, so its derivative with respect to the fitted
parameters ``theta`` comes from the Jacobians at ``d`` and at 0::

    d pct_i / d theta = 100 (dF_i(d)/dtheta / F_i(0) - F_i(d) dF_i(0)/dtheta / F_i(0)^2)

The Table 3 numbers are shipped in ``invstat/data`` (with their citation), so the example runs
anywhere. Run::

    python examples/fit_table3.py [--params NAME,NAME] [--iterations N] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources

import numpy as np
import pandas as pd

import invstat

BITE = "loads.bite_right_first_molar"
#: default fitted parameters (mm): the bite point's anterior-posterior coordinate (the bite moment
#: arm) and both medial pterygoid insertions (anterior-posterior and vertical). The bite point's
#: vertical coordinate is left out: for the tilted bite it changes the moment arm almost exactly
#: as the anterior coordinate does, so the two together are (nearly) not identifiable.
DEFAULT_PARAMS = (f"{BITE}.point.y",
                  "muscles.medial_pterygoid_right.insertion.y",
                  "muscles.medial_pterygoid_right.insertion.z",
                  "muscles.medial_pterygoid_left.insertion.y",
                  "muscles.medial_pterygoid_left.insertion.z")
ABBREV = {"SM": "superficial_masseter", "DM": "deep_masseter", "MP": "medial_pterygoid",
          "AT": "anterior_temporalis", "MT": "middle_temporalis", "PT": "posterior_temporalis"}


def load_table3(which: str) -> pd.DataFrame:
    """The paper's Table 3 block (``"translation"`` or ``"rotation"``), % change, indexed by
    the displacement, one column per ``SMw ... PTb``."""
    path = resources.files("invstat.data") / f"table3_distal_{which}_pct.csv"
    with resources.as_file(path) as p:
        df = pd.read_csv(p, comment="#")
    return df.set_index(df.columns[0])


def muscle_columns(model: invstat.Model) -> list[str]:
    """The Table 3 column (``SMw``, ``MPb``, ...) of each muscle of the model, in model order."""
    roles = model.muscle_roles()
    inv = {v: k for k, v in ABBREV.items()}
    out = []
    for name in model.muscles:
        base = name.rsplit("_", 1)[0]
        out.append(inv[base] + ("w" if roles[name] == "working" else "b"))
    return out


def percent_changes(model, key, steps, values, params, *, jac=True):
    """pct (len(steps), n) and, if ``jac``, d pct / d theta (len(steps), n, q)."""
    s0 = invstat.sensitivity(model, "spring", params=params, values=values)
    F0, J0 = s0.forces, s0.jacobian
    pct, dpct = [], []
    for d in steps:
        s = invstat.sensitivity(model, "spring", plan={key: float(d)}, params=params,
                                values=values)
        pct.append(100.0 * (s.forces / F0 - 1.0))
        if jac:
            dpct.append(100.0 * (s.jacobian / F0[:, None]
                                 - (s.forces / F0**2)[:, None] * J0))
    return np.array(pct), (np.array(dpct) if jac else None)


def fit(model=None, params=DEFAULT_PARAMS, *, iterations: int = 30, tol: float = 1e-9,
        verbose: bool = True) -> dict:
    """Gauss-Newton / Levenberg fit of ``params`` to Table 3's translation rows.

    Returns
    -------
    dict
        ``params``, ``initial`` and ``fitted`` values (mm), ``rms_initial`` and ``rms_fitted``
        (percentage points), ``history`` (rms per iteration), ``translation`` and
        ``rotation`` comparison DataFrames (model vs paper), ``rms_rotation`` before/after.
    """
    model = invstat.load_model(model or "default")
    params = list(params)
    table = load_table3("translation")
    cols = muscle_columns(model)
    steps = [d for d in table.index if d != 0]
    target = table.loc[steps, cols].to_numpy(float)
    theta0 = np.array([model.parameters()[p] for p in params])
    theta = theta0.copy()

    def residual(th, jac=True):
        pct, dpct = percent_changes(model, "dtr", steps, dict(zip(params, th, strict=True)),
                                    params, jac=jac)
        r = (pct - target).ravel()
        return r, (dpct.reshape(-1, len(params)) if jac else None)

    r, J = residual(theta)
    history = [float(np.sqrt(np.mean(r**2)))]
    lam = 1e-3
    for it in range(iterations):
        g = J.T @ r
        A = J.T @ J
        improved = False
        for _ in range(30):  # Levenberg damping: grow until the step reduces the residual
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A)), g)
            r_new, _ = residual(theta + step, jac=False)
            if r_new @ r_new < r @ r:
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
        theta = theta + step
        lam = max(lam / 10.0, 1e-12)
        rel = (r @ r - r_new @ r_new) / max(r @ r, 1e-300)
        r, J = residual(theta)
        history.append(float(np.sqrt(np.mean(r**2))))
        if verbose:
            print(f"iteration {it + 1}: rms {history[-1]:.4f} percentage points, "
                  f"|step| {np.linalg.norm(step):.3g} mm")
        if rel < tol:
            break

    fitted = dict(zip(params, theta, strict=True))

    def compare(which, key, values):
        tab = load_table3(which)
        st = [d for d in tab.index if d != 0]
        pct, _ = percent_changes(model, key, st, values, params, jac=False)
        paper = tab.loc[st, cols].to_numpy(float)
        rows = []
        for k, d in enumerate(st):
            for i, (name, c) in enumerate(zip(model.muscles, cols, strict=True)):
                rows.append({key: d, "muscle": name, "column": c, "paper_pct": paper[k, i],
                             "model_pct": pct[k, i], "error_pct": pct[k, i] - paper[k, i]})
        return pd.DataFrame(rows)

    initial = dict(zip(params, theta0, strict=True))
    translation = compare("translation", "dtr", fitted)
    rotation = compare("rotation", "drot", fitted)
    rotation0 = compare("rotation", "drot", initial)
    # diagnostic: the same rows if the paper's "counterclockwise" were invstat's negative drot
    flipped = compare("rotation", "drot", fitted)
    flipped["model_pct"] = [float(rotation.model_pct[(rotation.drot == -d)
                                                     & (rotation.muscle == m)].iloc[0])
                            for d, m in zip(flipped.drot, flipped.muscle, strict=True)]
    flipped["error_pct"] = flipped.model_pct - flipped.paper_pct
    return {
        "params": params, "initial": initial, "fitted": fitted,
        "rms_initial": history[0], "rms_fitted": history[-1], "history": history,
        "max_abs_translation_error": float(translation.error_pct.abs().max()),
        "translation": translation, "rotation": rotation,
        "rms_rotation_initial": float(np.sqrt(np.mean(rotation0.error_pct**2))),
        "rms_rotation_fitted": float(np.sqrt(np.mean(rotation.error_pct**2))),
        "rms_rotation_fitted_opposite_sign": float(np.sqrt(np.mean(flipped.error_pct**2))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default=",".join(DEFAULT_PARAMS),
                    help="comma-separated model parameters to fit")
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--out", help="write translation_fit.csv and rotation_prediction.csv here")
    args = ap.parse_args(argv)
    res = fit(params=[p.strip() for p in args.params.split(",") if p.strip()],
              iterations=args.iterations)
    print("\nfitted parameters (mm):")
    for p in res["params"]:
        print(f"  {p:48s} {res['initial'][p]:9.3f} -> {res['fitted'][p]:9.3f} "
              f"({res['fitted'][p] - res['initial'][p]:+.3f})")
    print(f"distal translation rows (fitted, {res['translation'].shape[0]} numbers): rms residual "
          f"{res['rms_initial']:.3f} -> {res['rms_fitted']:.3f} percentage points, max "
          f"{res['max_abs_translation_error']:.3f} ({len(res['history']) - 1} iterations)")
    rot = res["rotation"]
    print(f"distal rotation rows (predicted, not fitted): rms error "
          f"{res['rms_rotation_initial']:.3f} (bundled model) -> "
          f"{res['rms_rotation_fitted']:.3f} percentage points (fitted model)")
    print(f"  (with drot of the opposite sign, i.e. if the paper's 'counterclockwise' is "
          f"invstat's anterior-down rotation: {res['rms_rotation_fitted_opposite_sign']:.3f})")
    wide = rot.pivot_table(index="drot", columns="column", values="model_pct")
    print("\nfitted model, % change under drot (columns as Table 3):")
    print(wide[muscle_columns(invstat.load_model("default"))].round(2).to_string())
    if args.out:
        from pathlib import Path

        from invstat.io import write_with

        out = Path(args.out)
        write_with(out / "translation_fit.csv",
                   lambda t: res["translation"].to_csv(t, index=False, float_format="%.6g"))
        write_with(out / "rotation_prediction.csv",
                   lambda t: rot.to_csv(t, index=False, float_format="%.6g"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
