"""Timing of every criterion on the bundled default model (prints figures; not a test).

    python benchmarks/criteria.py [REPEATS]

For each criterion: the first solve (formulation + compile + solve), a repeated full solve
(``Criterion.solve``: backend, tie-break where needed, Result with reactions and residual) and
the bare backend solve of the compiled problem.
"""

from __future__ import annotations

import sys
import time

import invstat


def main(repeats: int = 50) -> None:
    model = invstat.load_model("default")
    eq = invstat.equilibrium(model)
    p = eq.p0
    print(f"{'criterion':22s} {'first ms':>9s} {'solve ms':>9s} {'backend ms':>10s}  solver")
    for name in ("min_force", "min_force_squared", "min_stress_cubed", "polynomial",
                 "min_max_activation", "min_energy", "min_joint_reaction", "weighted"):
        crit = invstat.make_criterion(name)
        t0 = time.perf_counter()
        res = crit.solve(eq, p)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(repeats):
            crit.solve(eq, p)
        full = (time.perf_counter() - t0) / repeats
        prob = crit.compiled(eq)
        t0 = time.perf_counter()
        for _ in range(repeats):
            prob.solve(p)
        bare = (time.perf_counter() - t0) / repeats
        flag = " (non-unique: tie-break stage + 2n range LPs)" if res.nonunique else ""
        print(f"{name:22s} {1e3 * first:9.1f} {1e3 * full:9.2f} {1e3 * bare:10.3f}  "
              f"{res.solver}{flag}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
