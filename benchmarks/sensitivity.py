"""Timing of ``invstat.sensitivity`` for every criterion on the bundled default model (prints
figures; not a test).

    python benchmarks/sensitivity.py [REPEATS]

For each criterion, for the 8 plan keys plus 4 model parameters: the first call (symbolic
build, compile, solve, derivative), a repeated Jacobian call (CasADi functions cached per
formulation, active set and parameter list), the first and a repeated call with the Hessian;
and the cost of the same Jacobian by central finite differences of re-solves (2 solves per
parameter).
"""

from __future__ import annotations

import sys
import time

import invstat

PARAMS = [*invstat.PLAN_KEYS, "muscles.medial_pterygoid_right.insertion.y",
          "muscles.superficial_masseter_right.pcsa", "loads.bite_right_first_molar.magnitude",
          "loads.bite_right_first_molar.point.z"]


def main(repeats: int = 5) -> None:
    model = invstat.load_model("default")
    print(f"{len(PARAMS)} parameters")
    print(f"{'criterion':22s} {'method':18s} {'first s':>8s} {'J ms':>8s} {'H first s':>9s} "
          f"{'J+H ms':>8s} {'FD ms':>8s}")
    for name in invstat.available_criteria():
        t0 = time.perf_counter()
        s = invstat.sensitivity(model, name, params=PARAMS)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(repeats):
            invstat.sensitivity(model, name, params=PARAMS)
        jac = (time.perf_counter() - t0) / repeats
        t0 = time.perf_counter()
        invstat.sensitivity(model, name, params=PARAMS, hessian=True)
        hes_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        invstat.sensitivity(model, name, params=PARAMS, hessian=True)
        hes = time.perf_counter() - t0
        t0 = time.perf_counter()
        for k in PARAMS[:4]:
            invstat.solve(model, name, plan={k: 1e-2})
            invstat.solve(model, name, plan={k: -1e-2})
        fd = (time.perf_counter() - t0) / 4 * len(PARAMS)
        print(f"{name:22s} {s.method:18s} {first:8.3f} {1e3 * jac:8.1f} {hes_first:9.2f} "
              f"{1e3 * hes:8.1f} {1e3 * fd:8.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
