"""Benchmark: the whole BSSO study under every registered criterion, with Jacobians.

    python benchmarks/bsso_every_criterion.py [--model default] [--n-random 1000]

For every criterion :func:`invstat.available_criteria` lists: the study of
:func:`invstat.studies.bsso.run_bsso` (the 81-case sweep, its Table 3, the superposition
check on the 10 seeded and ``n_random`` random combinations) and the Jacobians of every muscle
force with respect to every plan key the model supports at each of the 81 sweep cases
(:func:`invstat.jacobian_batch`). One untimed run first builds and caches the compiled problems
(JIT included) for one loaded model; the timed runs are the steady state of a session that
runs studies repeatedly. Prints the time per criterion (the best of ``--repeat`` timed runs of
it: on a shared machine the noise only adds time), the total and its ratio to the 1 s goal,
and the total of the slowest runs beside it.
"""

from __future__ import annotations

import argparse
import time
import warnings

import invstat
from invstat.studies.bsso import run_bsso, single_displacements


def one_criterion(model, name: str, n_random: int) -> tuple[int, int]:
    """Run the study and the sweep's Jacobians under ``name``; (solves, Jacobian entries)."""
    study = run_bsso(model, name, n_random=n_random, progress=False)
    keys = invstat.supported_plan_keys(model)
    plans = single_displacements(keys)[list(keys)]
    _, J = invstat.jacobian_batch(model, name, plans, wrt=list(keys))
    return len(study.cases) + len(study.combinations), J.size


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--n-random", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per criterion")
    args = ap.parse_args(argv)
    model = invstat.load_model(args.model)  # one Model object: its statics are built once
    names = list(invstat.available_criteria())
    warnings.simplefilter("ignore", invstat.InvstatWarning)
    t0 = time.perf_counter()
    for name in names:  # warm-up: compile and cache every problem
        one_criterion(model, name, args.n_random)
    cold = time.perf_counter() - t0
    best: dict[str, float] = {}
    worst: dict[str, float] = {}
    counts: dict[str, tuple[int, int]] = {}
    for _ in range(max(args.repeat, 1)):
        for name in names:
            t = time.perf_counter()
            counts[name] = one_criterion(model, name, args.n_random)
            dt = time.perf_counter() - t
            best[name] = min(best.get(name, dt), dt)
            worst[name] = max(worst.get(name, dt), dt)
    print(f"BSSO study ({args.model}, {args.n_random} random combinations) and the sweep's "
          f"Jacobians, per criterion (best of {max(args.repeat, 1)} runs):")
    for name in names:
        solves, rows = counts[name]
        print(f"  {name:22s} {best[name]:7.3f} s   {solves} solves, {rows} Jacobian entries")
    total = sum(best.values())
    print(f"every criterion ({len(names)}): {total:.2f} s (goal 1 s: "
          f"{'met' if total < 1.0 else 'not met'}, {total:.2f}x the goal; the slowest runs "
          f"{sum(worst.values()):.2f} s); first run with compilation {cold:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
