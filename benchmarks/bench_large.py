"""Large meshes: the tet4 growth cube (``problems.py``) up to ~500,000 DOFs, the AMG backend
side by side with Pardiso where the factorisation fits. Each case is one
``bench_solve.py --one cube N tet4 --solver S --once`` under ``/usr/bin/time -v`` (peak RSS per
solver), killed if its resident memory passes ``--limit-gib``.

    python benchmarks/bench_large.py                       # the default cases -> results/large.json
    python benchmarks/bench_large.py --cases amg:54 --merge
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: (solver, cube n): 46,875 / 117,912 / 288,300 / 499,125 DOFs
CASES = [("pardiso", 24), ("amg", 24), ("pardiso", 33), ("amg", 33), ("amg", 45), ("amg", 54)]


def _tree_rss(pid: int) -> int:
    import psutil

    try:
        root = psutil.Process(pid)
        return sum(p.memory_info().rss for p in [root, *root.children(recursive=True)])
    except psutil.Error:
        return 0


def run_case(solver: str, n: int, limit_gib: float) -> dict:
    env = dict(os.environ, JAXMORPH_CACHE_DIR="off", BENCH_LOG="1")
    cmd = ["/usr/bin/time", "-v", sys.executable, str(HERE / "bench_solve.py"), "--one", "cube", str(n), "tet4",
           "--solver", solver, "--once"]
    load = Path("/proc/loadavg").read_text().split()[:3]
    t0 = time.perf_counter()
    log = Path(f"/tmp/bench_large_{solver}_{n}.log")  # follow a long run: tail -f
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log.open("w"), text=True, env=env)
    killed = []

    def watch():
        while proc.poll() is None:
            if _tree_rss(proc.pid) > limit_gib * 2**30:
                killed.append(True)
                for c in __import__("psutil").Process(proc.pid).children(recursive=True):
                    c.kill()
                return
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()
    out, _ = proc.communicate()
    err = log.read_text()
    wall = time.perf_counter() - t0
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", err)
    peak = int(m.group(1)) / 1024 if m else None
    row = dict(solver=solver, n=n, wall_s=wall, peak_rss_mib_time_v=peak, loadavg_start=load,
               loadavg_end=Path("/proc/loadavg").read_text().split()[:3])
    if killed:
        row["error"] = f"killed: resident memory above {limit_gib} GiB"
    elif proc.returncode != 0:
        row["error"] = err[-3000:]
    else:
        row.update(json.loads(out.strip().splitlines()[-1]))
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default=None, help="e.g. amg:54,pardiso:33")
    ap.add_argument("--limit-gib", type=float, default=12.0)
    ap.add_argument("--out", default=str(HERE / "results" / "large.json"))
    ap.add_argument("--merge", action="store_true", help="replace/add rows in the existing file")
    args = ap.parse_args()
    from jaxmorph.io import atomic_write_json, environment

    cases = CASES if not args.cases else [(s, int(k)) for s, k in (c.split(":") for c in args.cases.split(","))]
    rows = json.loads(Path(args.out).read_text())["rows"] if args.merge and Path(args.out).exists() else []
    for solver, n in cases:
        row = run_case(solver, n, args.limit_gib)
        rows = [r for r in rows if (r["solver"], r["n"]) != (solver, n)] + [row]
        print(json.dumps({k: v for k, v in row.items() if k != "linear_solver_info"}), flush=True)
        atomic_write_json(args.out, dict(rows=rows, environment=environment()))


if __name__ == "__main__":
    main()
