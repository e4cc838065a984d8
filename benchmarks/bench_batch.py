"""Batch-solve benchmarks: cases per second and peak memory, with naive baselines as ratios.

Run from the repository root (not part of the test suite)::

    python benchmarks/bench_batch.py                 # full run (~2-4 min on 2 cores)
    python benchmarks/bench_batch.py --quick         # smaller N, for a smoke test
    python benchmarks/bench_batch.py --json out.json

Every measurement runs in its own fresh Python process (so its peak resident memory is its own,
read with ``os.wait4``); batch and baseline of a row run one after the other in the same
invocation, and the table reports their ratio. The machine is shared and noisy: compare ratios
of one run, not absolute figures across runs. The ``lp:``, ``smooth:``, criterion and
optimisation ``+jacobian`` rows (both sides) time :data:`REPEAT` runs after an untimed one
of the same size (maps, JIT, row-set guesses built) and keep the fastest (noise only adds
time).

Rows
----
spring            ``iter_batches`` on a dtr x drot grid (JIT closed form, threads), forces only;
                  baseline: per case, numeric statics and ``numpy.linalg.solve`` of the FULL
                  spring system (displacement q, forces F, independent reactions r).
spring+jacobian   the same with dF/dp for all 8 plan keys; baseline: the full-system solve
                  with central finite differences (17 solves per case).
sweep-1M          ``invstat sweep`` of 1,002,501 cases to Parquet (wall time and peak RSS of the
                  whole command).
<conic name>      ``solve_batch`` of a criterion solved by Clarabel; baseline: a per-case
                  Python loop that rebuilds and solves the cvxpy problem (Clarabel).
<ipopt name>      the same for criteria solved by Ipopt (cvxpy baseline with power cones).
lp:<name>         ``solve_batch`` of an LP-family criterion (min_force, min_max_activation,
                  min_joint_reaction) with the minimum-norm tie-break (the compiled
                  active-set solver, steady state after one untimed run of the same size); baseline:
                  the same batch with ``backend="clarabel"`` (the reference backend).
lp:<name>+jacobian  the same with ``jacobian_batch`` (3 parameters).
<name>+jacobian   ``jacobian_batch`` of an optimisation criterion (3 parameters: dtr,
                  pitch_left, the bite magnitude) on a dtr x drot grid; baseline:
                  ``invstat.sensitivity`` case by case.
smooth:<name>     (compiled smooth criteria) ``solve_batch`` of a separable smooth criterion by
                  the compiled dual Newton solver (JIT, mapped); baseline: the same batch with
                  the reference backend forced (``backend="clarabel"`` or ``"ipopt"``: the
                  batch before the compiled solver). The cvxpy rows of the same criteria above
                  compare the compiled batch with a cvxpy loop.
smooth:<name>+jac the compiled batch Jacobians (3 parameters); baseline: ``jacobian_batch``
                  with the reference backend forced.
study             ``run_bsso(n_random=5)`` (81 + 10 cases: Table 3 and superposition) under all
                  8 criteria, plus the spring Jacobian (8 plan keys) of every case; baseline:
                  the same 91 x 8 cases solved one at a time with ``invstat.solve`` (no
                  Jacobian, no study tables).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

#: Timed runs of the steady-state rows (the fastest is reported).
REPEAT = 3


def _best(run, repeat: int = REPEAT):
    """``(seconds of the fastest of repeat timed calls of run(), its result)``."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = run()
        dt = time.perf_counter() - t0
        if dt < best:
            best, out = dt, res
    return best, out


CONIC = ["min_force", "min_force_squared", "polynomial", "min_max_activation", "min_energy",
         "min_joint_reaction"]
IPOPT = [("min_stress_cubed", {}), ("polynomial", {"p": 3})]
ALL_CRITERIA = ["spring", "min_force", "min_force_squared", "min_stress_cubed", "polynomial",
                "min_max_activation", "min_energy", "min_joint_reaction"]


# -- the measurements (each runs in a child process) --------------------------------------------
def _grid(n):
    side = int(np.sqrt(n))
    a, b = np.meshgrid(np.linspace(-10, 10, side), np.linspace(-5, 5, max(n // side, 1)),
                       indexing="ij")
    return np.column_stack([a.ravel(), b.ravel()])


def m_spring(n, jac=False):
    import invstat
    from invstat.batch.batch import iter_batches

    model = invstat.load_model("default")
    X = _grid(n)
    wrt = list(invstat.PLAN_KEYS) if jac else None
    t0 = time.perf_counter()
    try:
        from invstat.problem.jit import MAP_BLOCK
    except ImportError:  # invstat before the compiled problem (for before/after runs)
        from invstat.batch.batch import MAP_BLOCK

    # one-time setup: JIT compile and the map of MAP_BLOCK cases (reported as compile_s)
    for _ in iter_batches(model, "spring", X[:2 * MAP_BLOCK], keys=["dtr", "drot"], wrt=wrt,
                          jit=True, diagnostics=False):
        pass
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    done = 0
    for _, out in iter_batches(model, "spring", X, keys=["dtr", "drot"], wrt=wrt, jit=True,
                               diagnostics=False):
        done += out["forces"].shape[0]
    dt = time.perf_counter() - t0
    t1 = time.perf_counter()
    if jac:
        invstat.jacobian_batch(model, "spring", X, keys=["dtr", "drot"], wrt=wrt, jit=True)
    else:
        invstat.solve_batch(model, "spring", X, keys=["dtr", "drot"], jit=True)
    df_dt = time.perf_counter() - t1
    return {"cases": done, "seconds": dt, "compile_s": compile_s,
            "dataframe_cases_per_s": done / df_dt}


def _full_spring(s, ind):
    """Naive: the full linear spring system, one dense numpy solve."""
    n = s.A_F.shape[1]
    AR = s.A_R[:, ind]
    m = AR.shape[1]
    K = np.zeros((6 + n + m, 6 + n + m))
    rhs = np.zeros(6 + n + m)
    # F_i + c_i a_i^T q = 0  (tension = stiffness * elongation, elongation = -a^T q)
    K[:n, :6] = s.stiffness[:, None] * s.A_F.T
    K[:n, 6:6 + n] = np.eye(n)
    # A_F F + A_R r = -w
    K[n:n + 6, 6:6 + n] = s.A_F
    K[n:n + 6, 6 + n:] = AR
    rhs[n:n + 6] = -s.w
    # A_R^T q = 0 (the supports do not move)
    K[n + 6:, :6] = AR.T
    x = np.linalg.solve(K, rhs)
    return x[6:6 + n]


def m_spring_naive(n, jac=False):
    import invstat

    model = invstat.load_model("default")
    eq = invstat.equilibrium(model)
    ind = eq.independent_columns
    X = _grid(4 * n)[:: 4][:n] if n > 10 else _grid(n)
    keys = list(invstat.PLAN_KEYS)
    h = 1e-4
    t0 = time.perf_counter()
    F = None
    for x in X:
        p = eq.parameter_vector({"dtr": float(x[0]), "drot": float(x[1])})
        F = _full_spring(eq.numeric(p), ind)
        if jac:
            for k in range(len(keys)):
                pu, pd_ = p.copy(), p.copy()
                pu[k] += h
                pd_[k] -= h
                _ = (_full_spring(eq.numeric(pu), ind) - _full_spring(eq.numeric(pd_), ind)) / (
                    2 * h)
    dt = time.perf_counter() - t0
    ref = invstat.solve(model, "spring", plan={"dtr": float(X[-1, 0]), "drot": float(X[-1, 1])})
    return {"cases": len(X), "seconds": dt,
            "check_max_rel_diff": float(np.max(np.abs(F - ref.x)) / np.max(np.abs(ref.x)))}


def m_sweep_1m(_n):
    out = os.path.join(tempfile.mkdtemp(), "sweep.parquet")
    exe = os.path.join(os.path.dirname(sys.executable), "invstat")
    t0 = time.perf_counter()
    subprocess.run([exe, "sweep", "default", "--grid", "dtr=-10:10:0.01", "--grid",
                    "drot=-5:5:0.02", "--out", out, "--no-progress"], check=True,
                   stdout=subprocess.DEVNULL)
    dt = time.perf_counter() - t0
    size = os.path.getsize(out)
    os.remove(out)
    return {"cases": 2001 * 501, "seconds": dt, "file_mb": size / 2**20}


def m_criterion(n, name, options=None, jit=None):
    import invstat

    model = invstat.load_model("default")
    X = _grid(n)
    kw = {"options": options or None, "jit": jit}
    t0 = time.perf_counter()
    invstat.solve_batch(model, name, X[:2], keys=["dtr", "drot"], **kw)  # build once
    compile_s = time.perf_counter() - t0

    def run():
        return invstat.solve_batch(model, name, X, keys=["dtr", "drot"], diagnostics=True, **kw)

    run()  # the steady state: maps of the full block size built (JIT, guesses)
    dt, (_, d) = _best(run)
    out = {"cases": len(X), "seconds": dt, "method": d.method,
           "optimal": int((d.table["status"] == "optimal").sum())}
    if jit:
        out["build_s"] = compile_s
        out["fallback"] = int(getattr(d, "fallback", 0))
    return out


JACOBIAN_WRT = ["dtr", "pitch_left", "loads.bite_right_first_molar.magnitude"]


def m_opt_jacobian(n, name, options=None, jit=None):
    """``jacobian_batch`` of an optimisation criterion (3 parameters) on a dtr x drot grid."""
    import invstat

    model = invstat.load_model("default")
    X = _grid(n)
    kw = {"options": options or None, "jit": jit}
    invstat.jacobian_batch(model, name, X[:2], keys=["dtr", "drot"], wrt=JACOBIAN_WRT, **kw)

    def run():
        return invstat.jacobian_batch(model, name, X, keys=["dtr", "drot"], wrt=JACOBIAN_WRT,
                                      **kw)

    run()  # the steady state
    dt, _ = _best(run)
    return {"cases": len(X), "seconds": dt}


def m_sensitivity_loop(n, name):
    """Baseline: ``invstat.sensitivity`` case by case (3 parameters)."""
    import invstat

    model = invstat.load_model("default")
    X = _grid(n)
    invstat.sensitivity(model, name, params=JACOBIAN_WRT)
    t0 = time.perf_counter()
    for x in X:
        invstat.sensitivity(model, name, plan={"dtr": float(x[0]), "drot": float(x[1])},
                            params=JACOBIAN_WRT)
    return {"cases": len(X), "seconds": time.perf_counter() - t0}


def _cvxpy_case(eq, p, name, options):
    import cvxpy as cp

    s = eq.numeric(p)
    n, m = s.A_F.shape[1], s.A_R.shape[1]
    F = cp.Variable(n)
    r = cp.Variable(m)
    cons = [s.A_F @ F + s.A_R @ r == -s.w, F >= 0]
    if name == "min_force":
        obj = cp.sum(F)
    elif name == "min_force_squared":
        obj = cp.sum_squares(F)
    elif name == "polynomial" and options.get("p", 2) == 2:
        obj = cp.sum_squares(cp.multiply(1 / s.fmax, F))
    elif name == "polynomial":
        obj = cp.sum(cp.power(cp.multiply(1 / s.fmax, F), options["p"]))
    elif name == "min_stress_cubed":
        obj = cp.sum(cp.power(cp.multiply(1 / s.pcsa, F), 3))
    elif name == "min_max_activation":
        obj = cp.max(cp.multiply(1 / s.fmax, F))
    elif name == "min_energy":
        obj = cp.sum(cp.multiply(1 / (2 * s.stiffness), cp.square(F)))
    elif name == "min_joint_reaction":
        # reaction scalars -> support vectors, sum of squared reaction vectors
        vecs = {}
        for j, (sup, d) in enumerate(eq.support_columns):
            dvec = np.asarray(eq.model.supports[sup].directions[d], float)
            vecs.setdefault(sup, []).append((j, dvec))
        obj = 0
        for items in vecs.values():
            M = np.zeros((3, m))
            for j, dvec in items:
                M[:, j] = dvec
            obj = obj + cp.sum_squares(M @ r)
    else:  # pragma: no cover
        raise ValueError(name)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    return F.value


def m_cvxpy(n, name, options=None):
    import invstat

    model = invstat.load_model("default")
    eq = invstat.equilibrium(model)
    X = _grid(n)
    t0 = time.perf_counter()
    for x in X:
        F = _cvxpy_case(eq, eq.parameter_vector({"dtr": float(x[0]), "drot": float(x[1])}),
                        name, options or {})
    dt = time.perf_counter() - t0
    ref = invstat.solve(model, name, plan={"dtr": float(X[-1, 0]), "drot": float(X[-1, 1])},
                        options=options)
    return {"cases": len(X), "seconds": dt,
            "check_max_rel_diff": float(np.max(np.abs(F - ref.x)) / np.max(np.abs(ref.x)))}


def m_study(_n):
    import invstat
    from invstat.studies.bsso import run_bsso

    model = invstat.load_model("default")
    run_bsso(model, "spring", n_random=5, progress=False)  # imports and first builds
    t0 = time.perf_counter()
    cases = 0
    for name in ALL_CRITERIA:
        s = run_bsso(model, name, n_random=5, progress=False)  # 81 + 5 planned + 5 random
        cases += len(s.cases) + len(s.combinations)
    plans = pd_plan_table(s)
    invstat.jacobian_batch(model, "spring", plans)  # all 8 plan keys, every case
    dt = time.perf_counter() - t0
    return {"cases": cases, "seconds": dt, "jacobian_cases": len(plans)}


def pd_plan_table(study):
    import pandas as pd

    import invstat

    both = pd.concat([study.cases, study.combinations], ignore_index=True)
    return both[[c for c in both.columns if c in invstat.PLAN_KEYS]].fillna(0.0)


def m_study_naive(_n):
    import invstat
    from invstat.studies.bsso import run_bsso

    model = invstat.load_model("default")
    plans = pd_plan_table(run_bsso(model, "spring", n_random=5, progress=False))
    rows = [{k: float(v) for k, v in r.items()} for _, r in plans.iterrows()]
    t0 = time.perf_counter()
    for name in ALL_CRITERIA:
        for r in rows:
            invstat.solve(model, name, plan=r)
    dt = time.perf_counter() - t0
    return {"cases": len(rows) * len(ALL_CRITERIA), "seconds": dt}


# -- compiled LP solver rows (min_force, min_max_activation, and the QP min_joint_reaction,
# whose Hessian is zero in the forces) -----------------------------------------------------------
#: The LP-family criteria with the minimum-norm tie-break, solved by the compiled active-set
#: solver under backend="auto"; the reference is the same batch with backend="clarabel".
LP_CRITERIA = ["min_force", "min_max_activation", "min_joint_reaction"]


def m_lp(n, name, backend="auto", jac=False):
    """``solve_batch`` (``jac``: ``jacobian_batch``, 3 parameters) of an LP criterion on a dtr x
    drot grid, after one untimed run of the same size (JIT, maps and active-set guesses
    built: the steady state of a long study), the fastest of :data:`REPEAT`.
    ``backend="clarabel"``: the reference."""
    import invstat

    model = invstat.load_model("default")
    X = _grid(n)
    opts = {"backend": backend}

    def run():
        if jac:
            return invstat.jacobian_batch(model, name, X, keys=["dtr", "drot"],
                                          wrt=JACOBIAN_WRT, options=opts, diagnostics=True)
        return invstat.solve_batch(model, name, X, keys=["dtr", "drot"], options=opts,
                                   diagnostics=True)

    t0 = time.perf_counter()
    run()
    first = time.perf_counter() - t0
    dt, out = _best(run)
    d = out[-1]
    return {"cases": len(X), "seconds": dt, "first_run_s": first, "method": d.method,
            "optimal": int((d.table["status"] == "optimal").sum()),
            "nonunique": int(d.table["nonunique"].sum())}


def lp_rows(q: bool) -> list:
    """The compiled-LP rows: compiled vs the reference backend forced, forces and Jacobians."""
    rows = []
    for name in LP_CRITERIA:
        rows.append((f"lp:{name}", {"measure": "lp", "n": 2000 if q else 40_000, "name": name},
                     {"measure": "lp", "n": 40 if q else 300, "name": name,
                      "backend": "clarabel"}))
        rows.append((f"lp:{name}+jacobian",
                     {"measure": "lp", "n": 2000 if q else 40_000, "name": name, "jac": True},
                     {"measure": "lp", "n": 20 if q else 100, "name": name,
                      "backend": "clarabel", "jac": True}))
    return rows


MEASURES = {"lp": m_lp, "spring": m_spring, "spring_naive": m_spring_naive, "sweep_1m": m_sweep_1m,
            "criterion": m_criterion, "cvxpy": m_cvxpy, "study": m_study,
            "study_naive": m_study_naive, "opt_jacobian": m_opt_jacobian,
            "sensitivity_loop": m_sensitivity_loop}


# -- compiled smooth criteria (the dual Newton solver) -------------------------------------------
#: Separable smooth criteria: (label, name, options, reference backend).
SMOOTH = [("min_force_squared", "min_force_squared", {}, "clarabel"),
          ("polynomial(p=2)", "polynomial", {"p": 2}, "clarabel"),
          ("min_energy", "min_energy", {}, "clarabel"),
          ("min_stress_cubed", "min_stress_cubed", {}, "ipopt"),
          ("polynomial(p=3)", "polynomial", {"p": 3}, "ipopt"),
          ("polynomial(p=2.5)", "polynomial", {"p": 2.5}, "ipopt"),
          ("min_stress_cubed+ub", "min_stress_cubed", {"upper_bounds": True}, "ipopt")]


def smooth_rows(q: bool) -> list:
    """Rows ``smooth:<label>`` (compiled vs the reference backend) and ``smooth:<label>+jac``."""
    rows = []
    for label, name, opts, ref in SMOOTH:
        slow = ref == "ipopt"
        rows.append((f"smooth:{label}",
                     {"measure": "criterion", "n": 20_000 if q else 200_000, "name": name,
                      "options": opts, "jit": True},
                     {"measure": "criterion", "n": (60 if slow else 200) if q
                      else (400 if slow else 2000), "name": name,
                      "options": {**opts, "backend": ref}}))
    for label, name, opts, ref in SMOOTH[:1] + SMOOTH[3:4]:
        rows.append((f"smooth:{label}+jac",
                     {"measure": "opt_jacobian", "n": 20_000 if q else 100_000, "name": name,
                      "options": opts, "jit": True},
                     {"measure": "opt_jacobian", "n": 60 if q else 300, "name": name,
                      "options": {**opts, "backend": ref}}))
    return rows


# -- the driver -----------------------------------------------------------------------------------
def _child(spec: dict) -> dict:
    """Run one measurement in a fresh interpreter; add its peak RSS (MiB)."""
    proc = subprocess.Popen([sys.executable, __file__, "--child", json.dumps(spec)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = proc.stdout, proc.stderr
    _, status, usage = os.wait4(proc.pid, 0)
    text, errtext = out.read(), err.read()
    if status != 0:
        raise RuntimeError(f"benchmark {spec} failed:\n{errtext}")
    res = json.loads(text.strip().splitlines()[-1])
    res["peak_rss_mib"] = usage.ru_maxrss / 1024.0  # Linux: KiB
    res["cases_per_s"] = res["cases"] / res["seconds"]
    return res


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    import casadi

    return (f"{cpu}, {os.cpu_count()} logical cores, Linux {platform.release()}, Python "
            f"{platform.python_version()}, CasADi {casadi.__version__}; load average at start "
            f"{load:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small N (smoke test)")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    ap.add_argument("--only", metavar="ROWS", help="comma-separated row names")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        spec = json.loads(args.child)
        fn = MEASURES[spec.pop("measure")]
        print(json.dumps(fn(**spec)))
        return 0

    q = args.quick
    rows_spec = [
        ("spring", {"measure": "spring", "n": 100_000 if q else 1_000_000},
         {"measure": "spring_naive", "n": 300 if q else 3000}),
        ("spring+jacobian", {"measure": "spring", "n": 30_000 if q else 300_000, "jac": True},
         {"measure": "spring_naive", "n": 30 if q else 300, "jac": True}),
        ("sweep-1M", {"measure": "sweep_1m", "_n": 0}, None),
    ]
    for name in CONIC:
        slow = name in ("min_force", "min_max_activation", "min_joint_reaction")
        n = (40 if slow else 200) if q else (150 if slow else 2000)
        rows_spec.append((name, {"measure": "criterion", "n": n, "name": name},
                          {"measure": "cvxpy", "n": 20 if q else 100, "name": name}))
    for name, opts in IPOPT:
        label = name + ("(p=3)" if opts else "")
        rows_spec.append((label, {"measure": "criterion", "n": 60 if q else 500, "name": name,
                                  "options": opts},
                          {"measure": "cvxpy", "n": 20 if q else 100, "name": name,
                           "options": opts}))
    for name in ("min_force_squared", "min_stress_cubed"):
        rows_spec.append((f"{name}+jacobian",
                          {"measure": "opt_jacobian", "n": 60 if q else 400, "name": name},
                          {"measure": "sensitivity_loop", "n": 10 if q else 60,
                           "name": name}))
    rows_spec += lp_rows(q)  # compiled LP solver vs the reference backend
    rows_spec += smooth_rows(q)
    rows_spec.append(("study", {"measure": "study", "_n": 0},
                      {"measure": "study_naive", "_n": 0}))
    if args.only:
        keep = set(args.only.split(","))
        rows_spec = [r for r in rows_spec if r[0] in keep]
    if q:
        rows_spec = [r for r in rows_spec if r[0] != "sweep-1M"]

    desc = machine()
    print(f"machine: {desc}")
    rows = []
    for label, batch, base in rows_spec:
        b = _child(batch)
        n = _child(base) if base else None
        row = {"row": label, "batch": b, "baseline": n,
               "speedup": (b["cases_per_s"] / n["cases_per_s"]) if n else None}
        rows.append(row)
        print(f"  {label:22s} {b['cases_per_s']:>12,.0f} cases/s  peak {b['peak_rss_mib']:6.0f} "
              f"MiB" + (f"  baseline {n['cases_per_s']:>9,.1f} cases/s  x{row['speedup']:,.0f}"
                        if n else ""), flush=True)

    from rich.console import Console
    from rich.table import Table

    t = Table(title="invstat batch benchmarks (ratios from one run)")
    for c in ("case", "batch cases/s", "ms/case", "peak MiB", "baseline cases/s", "ratio",
              "note"):
        t.add_column(c, justify="left" if c in ("case", "note") else "right")
    for r in rows:
        b, n = r["batch"], r["baseline"]
        note = []
        if "compile_s" in b:
            note.append(f"compile {b['compile_s']:.2f} s; DataFrame path "
                        f"{b['dataframe_cases_per_s']:,.0f}/s")
        if "build_s" in b:
            note.append(f"build+JIT {b['build_s']:.1f} s; {b['fallback']} fell back")
        if "method" in b:
            note.append(b["method"] + (f" (first run {b['first_run_s']:.2f} s)"
                                       if "first_run_s" in b else ""))
        if "file_mb" in b:
            note.append(f"{b['cases']:,} cases in {b['seconds']:.2f} s, {b['file_mb']:.0f} MB")
        if n and "check_max_rel_diff" in n:
            note.append(f"baseline vs invstat {n['check_max_rel_diff']:.0e}")
        t.add_row(r["row"], f"{b['cases_per_s']:,.0f}", f"{1e3 / b['cases_per_s']:.4f}",
                  f"{b['peak_rss_mib']:.0f}",
                  f"{n['cases_per_s']:,.1f}" if n else "-",
                  f"{r['speedup']:,.0f}x" if n else "-", "; ".join(note))
    Console(width=160).print(t)
    doc = {"machine": desc, "command": "python benchmarks/bench_batch.py"
           + (" --quick" if q else ""), "rows": rows}
    print(json.dumps(doc))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
