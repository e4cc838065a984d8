"""``scheduler="local:N"``: everything on 127.0.0.1, no dashboard, no scratch left."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pandas as pd
import pytest

from invstat.batch.dask import client_for as _client_for
from invstat.batch.dask import max_local_workers
from invstat.errors import OptionError

SCRIPT = textwrap.dedent("""
    import json, sys, urllib.error, urllib.request
    import psutil
    from invstat.batch.dask import client_for as _client_for
    from invstat.batch.dask import close_owned as _close_owned

    if __name__ == "__main__":
        client, owned = _client_for("local:1")
        me = psutil.Process()
        listening = []
        for proc in [me, *me.children(recursive=True)]:
            for c in proc.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    listening.append([c.laddr.ip, c.laddr.port])
        http = client.cluster.scheduler.http_server
        ports = [s.getsockname()[1] for s in http._sockets.values()]
        codes = []
        for port in ports:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=10)
                codes.append(200)
            except urllib.error.HTTPError as exc:
                codes.append(exc.code)
        out = {"address": client.scheduler.address, "listening": listening,
               "http_codes": codes}
        _close_owned(client)
        print(json.dumps(out))
""")


def test_local_cluster_listens_on_localhost_only_and_has_no_dashboard(tmp_path):
    script = tmp_path / "probe.py"
    script.write_text(SCRIPT)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "TMPDIR": str(tmp)}, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["address"].startswith("tcp://127.0.0.1:")
    assert out["listening"], "the scheduler should listen somewhere"
    assert {ip for ip, _ in out["listening"]} == {"127.0.0.1"}  # never 0.0.0.0 or ::
    assert out["http_codes"] and all(c == 404 for c in out["http_codes"])  # no dashboard page
    assert list(tmp.iterdir()) == []  # no dask-scratch-space, no invstat-dask-* left


def test_sweep_on_local_cluster_leaves_no_scratch(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "d.csv"
    proc = subprocess.run([sys.executable, "-m", "invstat", "sweep", "default", "-g",
                           "dtr=-2:2:1", "--jit", "--scheduler", "local:2", "--out", str(out),
                           "--no-progress"], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "TMPDIR": str(tmp)}, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert len(pd.read_csv(out)) == 5
    assert list(tmp.iterdir()) == []  # workers' JIT builds went into the removed scratch
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "tmp"]


@pytest.mark.parametrize("spec", ["foo", "local:0", "local:-1", "local:x", "localhost",
                                  f"local:{max_local_workers() + 1}", "local:100000",
                                  "tcp://", "tcp://127.0.0.1:notaport"])
def test_bad_scheduler_is_an_option_error(spec):
    with pytest.raises(OptionError, match="scheduler"):
        _client_for(spec)
