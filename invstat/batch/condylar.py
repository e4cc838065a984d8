"""The condylar loads of a batch: ``solve_batch(..., outputs=("forces", "condylar_loads"))``.

Every case's reaction at every support, its compressive load along the joint normal, its
magnitude and angle to the normal (:mod:`invstat.condylar`) and whether they are statically
determinate. Closed forms (and optimisation criteria without reaction variables) give them
from the batch's forces with the minimum-norm reactions (from the compiled kernel when it
computed them); criteria whose reactions are decision variables take them from the batch's
optimum with each case's split of the reactions, and criteria solved case by case from each
case's own solve.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import invstat.problem.jit as jit_tools
from invstat.arrays import product_index
from invstat.condylar import load_quantities
from invstat.problem.cases import CaseChunk
from invstat.problem.compiled import CompiledProblem
from invstat.statics.determinacy import joint_normals, reaction_function

__all__ = ["CONDYLAR_FIELDS", "condylar_frame"]

#: The per-support fields of ``solve_batch(..., outputs=("forces", "condylar_loads"))``.
CONDYLAR_FIELDS = ("Rx", "Ry", "Rz", "compressive", "magnitude", "angle_deg", "determinate")


def _reaction_map(cp: CompiledProblem, names, base, n_cases: int):
    """The minimum-norm reactions ``(F, x) -> R`` mapped over a block of cases (CasADi's
    virtual machine), and the block size; kept with the compiled problem."""
    size = min(jit_tools.MAP_BLOCK, n_cases)
    fn, maps = cp.memo(("reaction_function", tuple(names), np.asarray(base, float).tobytes()),
                       lambda: (reaction_function(cp.eq, names, base), {}))
    if size not in maps:  # building a map costs time in proportion to its size
        maps[size] = fn.map(size)
    return maps[size], size


def condylar_frame(cp: CompiledProblem, chunk: CaseChunk, forces, reactions, split=None):
    """The ``condylar_loads`` DataFrame of :func:`invstat.solve_batch` (see there).

    Parameters
    ----------
    cp : CompiledProblem
    chunk : CaseChunk
        All the cases (their varied values).
    forces : pandas.DataFrame, (N, n_muscles), N
        The batch's forces.
    reactions : (N, 3 n_supports) float or None
        The reactions the compiled problem computed with the forces (a closed form's minimum
        norm, or an optimisation criterion's reaction variables).
    split : list of str or None
        With an optimisation criterion's reaction variables: each case's split
        (:func:`invstat.statics.determinacy.split_of_solution`).
    """
    import pandas as pd

    eq = cp.eq
    F = forces.to_numpy(dtype=float)
    c, ns = F.shape[0], len(eq.model.supports)
    R = np.full((c, ns, 3), np.nan)
    det = np.zeros((c, ns), bool)
    ok = np.flatnonzero(np.all(np.isfinite(F), axis=1))
    form = getattr(cp, "form", None)
    own = cp.kind == "criterion" or (form is not None and form.reaction_index is not None)
    if own and reactions is not None and split is not None:
        # the criterion's reaction variables from the batch, with each case's split: the
        # determinacy of solve() (every support fixed where the criterion fixes the split)
        R[ok] = np.asarray(reactions, float)[ok].reshape(-1, ns, 3)
        P = chunk.P
        for i in ok:
            if split[i] == "criterion":
                det[i] = True
            else:
                loads = eq.condylar_loads(P[:, i], R[i], split=split[i])
                det[i] = [ld.determinate for ld in loads.values()]
    elif own:
        # the criterion's own solve, case by case (a criterion without a compiled batch, or
        # reactions not returned by the batch)
        for i in ok:
            res = cp.solve(chunk.parameters(int(i)))
            if res.condylar_loads is not None:
                R[i] = res.reactions
                det[i] = [ld.determinate for ld in res.condylar_loads.values()]
    elif ok.size:
        if reactions is not None:
            R[ok] = np.asarray(reactions, float)[ok].reshape(-1, ns, 3)
        else:  # optimisation criteria without reaction variables: the minimum norm
            X = chunk.X
            fm, size = _reaction_map(cp, chunk.names, chunk.base, ok.size)
            for start in range(0, ok.size, size):
                rows = ok[start:start + size]
                Fb = np.repeat(F[rows[:1]], size, axis=0)
                Xb = np.repeat(X[rows[:1]], size, axis=0)
                Fb[:rows.size], Xb[:rows.size] = F[rows], X[rows]
                out = np.asarray(fm(Fb.T, Xb.T), float).T[:rows.size]
                R[rows] = out.reshape(-1, ns, 3)
        loads = eq.condylar_loads(np.array(chunk.base, float), np.zeros((ns, 3)))
        det[ok] = [ld.determinate for ld in loads.values()]
    q = load_quantities(R, joint_normals(eq.model))
    cols = product_index([list(eq.model.supports), CONDYLAR_FIELDS], ["support", "field"])
    data: dict[int, Any] = {}  # by position: the frame takes the shared column index after
    for j in range(ns):
        for a in range(3):
            data[len(data)] = R[:, j, a]
        for k in range(3):  # compressive, magnitude, angle_deg
            data[len(data)] = q[:, j, k]
        data[len(data)] = det[:, j]
    frame = pd.DataFrame(data, index=forces.index, copy=False)
    frame.columns = cols
    return frame
