"""OpenSim's static optimization per frame against invstat's batch on the same exported model
(prints figures; not a test).

    python benchmarks/opensim_static_optimization.py --opensim-python .venv-opensim/bin/python

The default model is exported to ``.osim`` and imported back; OpenSim's ``StaticOptimization``
(activation exponent 2 and 3, ``use_muscle_physiology = false``, ``a <= 1``, OpenSim's default
convergence criterion 1e-4 unless ``--convergence`` says otherwise)
runs over constant motions of two lengths in its own environment and process
(``tools/opensim_check/opensim_side.py bench``), and the time per frame is the difference of the
two runs divided by the difference of their frames (the tool's start-up cancels). invstat's
``solve_batch`` solves the same problem under ``polynomial`` with ``upper_bounds = true`` for N
cases whose bite magnitude varies by +-5 %: by the compiled dual Newton solver (the default;
JIT from 20,000 cases) and, on ``--reference-cases`` cases, by the reference backend forced
(p = 2: Clarabel; p = 3: Ipopt). All sides run in the same invocation, one after the other; the
ratios are the figures to quote.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

import invstat
from invstat.interop import export_osim, import_osim

ROOT = Path(__file__).resolve().parents[1]
SIDE = ROOT / "tools" / "opensim_check" / "opensim_side.py"
LOAD = "loads.bite_right_first_molar.magnitude"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--opensim-python", default=str(ROOT / ".venv-opensim" / "bin" / "python"))
    ap.add_argument("--frames", default="50,500", help="two motion lengths (frames)")
    ap.add_argument("--cases", type=int, default=20000, help="invstat batch cases")
    ap.add_argument("--reference-cases", type=int, default=500,
                    help="invstat batch cases with the reference backend forced")
    ap.add_argument("--convergence", type=float, default=1e-4,
                    help="OpenSim's optimizer convergence criterion (its default: 1e-4)")
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    if not Path(args.opensim_python).exists():
        sys.exit(f"no OpenSim environment at {args.opensim_python}: build it with "
                 "`python3 -m venv .venv-opensim && .venv-opensim/bin/pip install opensim`")
    n1, n2 = (int(x) for x in args.frames.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        out = export_osim("default", tmp_path / "default.osim", mesh=False)
        model, _ = import_osim(out.path)
        res_file = tmp_path / "bench.json"
        t0 = time.perf_counter()
        subprocess.run([os.path.abspath(args.opensim_python), str(SIDE), "bench",
                        str(out.path), str(res_file),
                        "--frames", f"{n1},{n2}", "--exponents", "2,3",
                        "--convergence", repr(args.convergence)], check=True,
                       cwd=tmp, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        bench = json.loads(res_file.read_text())
    rows = []
    mag = model.loads["bite_right_first_molar"].magnitude
    cases = pd.DataFrame({LOAD: mag * np.linspace(0.95, 1.05, args.cases)})
    for p in (2.0, 3.0):
        r = {x["frames"]: x for x in bench["rows"] if x["exponent"] == p}
        per_frame = (r[n2]["seconds"] - r[n1]["seconds"]) / (n2 - n1)
        options = {"p": p, "upper_bounds": True}
        jit = args.cases >= 20000
        invstat.solve_batch(model, "polynomial", cases.iloc[:20], options=options,
                            jit=jit)  # warm-up (and JIT)
        t0 = time.perf_counter()
        forces = invstat.solve_batch(model, "polynomial", cases, options=options, jit=jit)
        batch = (time.perf_counter() - t0) / args.cases
        ref_opts = {**options, "backend": "clarabel" if p == 2 else "ipopt"}
        ref_cases = cases.iloc[::max(1, args.cases // args.reference_cases)]
        invstat.solve_batch(model, "polynomial", ref_cases.iloc[:5], options=ref_opts)
        t0 = time.perf_counter()
        invstat.solve_batch(model, "polynomial", ref_cases, options=ref_opts)
        reference = (time.perf_counter() - t0) / len(ref_cases)
        single = invstat.solve(model, "polynomial", options=options).muscle_forces
        os_forces = r[n2]["forces"]
        agree = max(abs(single[k] - os_forces[k]) for k in single) / max(single.values())
        mid = forces.iloc[int(np.argmin(np.abs(cases[LOAD].to_numpy() - mag)))]
        rows.append({"exponent": p, "opensim_failed": r[n2]["failed"],
                     "opensim_ms_per_frame": per_frame * 1e3,
                     "invstat_batch_ms_per_case": batch * 1e3,
                     "invstat_reference_ms_per_case": reference * 1e3,
                     "ratio": per_frame / batch, "reference_ratio": per_frame / reference,
                     "forces_rel_diff": agree,
                     "batch_case_rel_diff": float(np.max(np.abs(mid.to_numpy() - np.array(
                         [single[k] for k in forces.columns]))) / max(single.values()))})
    print(f"opensim {bench['opensim_version']} (convergence {args.convergence:g}); invstat "
          f"batch of {args.cases} cases; {os.cpu_count()} cores; load average "
          f"{os.getloadavg()[0]:.2f}; OpenSim side {wall:.1f} s in total")
    print(f"{'criterion':18s} {'OpenSim ms/frame':>17s} {'invstat ms/case':>16s} {'ratio':>7s} "
          f"{'reference ms/case':>18s} {'ratio':>7s} {'forces vs OpenSim':>18s}")
    for r in rows:
        print(f"sum a^{r['exponent']:g}{'':12s} {r['opensim_ms_per_frame']:17.3f} "
              f"{r['invstat_batch_ms_per_case']:16.4f} {r['ratio']:6.0f}x "
              f"{r['invstat_reference_ms_per_case']:18.4f} {r['reference_ratio']:6.1f}x "
              f"{r['forces_rel_diff']:18.1e}")
    if args.json:
        Path(args.json).write_text(json.dumps({"opensim": bench["opensim_version"],
                                               "cases": args.cases, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
