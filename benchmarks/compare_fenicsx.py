"""jaxmorph against FEniCSx on the same meshes, problems and tolerance, run back to back.

    python benchmarks/compare_fenicsx.py [--sizes 'cube=10,24;beam=4,8'] [--merge]

Each jaxmorph configuration runs twice: with no compilation cache (compile time and XLA's
compilation memory in the peak: the first run of a new mesh size) and again from a compilation
cache that a first process has filled (what a user's later runs and every sweep worker get; the
FEniCSx peer likewise reuses the forms FFCx compiled in an earlier run). Both are in each row.

For each case the jaxmorph mesh is exported to npz, solved by ``peer_fenicsx.py`` (Debian's
python3-dolfinx; skipped when absent) and by ``bench_solve.py --one`` (each in its own process,
so peak memory is per solver). Writes benchmarks/results/fenicsx_compare.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _run_jaxmorph(cmd, env) -> dict:
    """One ``bench_solve.py --one`` process; its last stdout line is the JSON record."""
    res = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, **env))
    return json.loads(res.stdout.strip().splitlines()[-1]) if res.returncode == 0 else {"error": res.stderr[-2000:]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="cube=10,24;beam=4,8")
    ap.add_argument("--out", default=str(HERE / "results" / "fenicsx_compare.json"))
    ap.add_argument("--merge", action="store_true", help="replace only the rows of the given sizes")
    args = ap.parse_args()
    from jaxmorph.io import atomic_write_json, environment
    from problems import PROBLEMS

    sizes = {k: [int(v) for v in vs.split(",")] for k, vs in (s.split("=") for s in args.sizes.split(";"))}
    rows = []
    if args.merge and Path(args.out).exists():
        rows = [r for r in json.loads(Path(args.out).read_text())["rows"]
                if r["n"] not in sizes.get(r["problem"], [])]
    tmp = Path(tempfile.mkdtemp(prefix="jaxmorph-peer-"))
    for prob, ns in sizes.items():
        for n in ns:
            mesh = PROBLEMS[prob][0](n, "tet4")
            npz = tmp / f"{prob}{n}.npz"
            np.savez(npz, points=mesh.points, cells=mesh.cells)
            # the peer's continuation copies jaxmorph's; FEniCSx's Newton has no line search and
            # needs load steps on the beam, so both are also run with the same 10 initial steps
            # (initial steps, tangent predictor): jaxmorph's best beam setting is 4 + predictor
            configs = [(1, False)] if prob == "cube" else [(1, False), (10, False), (4, True)]
            peer_json = tmp / f"{prob}{n}.peer.json"
            subprocess.run(["/usr/bin/python3" if Path("/usr/bin/python3").exists() else sys.executable,
                            str(HERE / "peer_fenicsx.py"), "--mesh", str(npz), "--problem", prob,
                            "--steps", "10" if prob == "beam" else "1", "--out", str(peer_json)],
                           capture_output=True, text=True)
            raw = json.loads(peer_json.read_text()) if peer_json.exists() else {"skipped": "no output"}
            peer = dict(skipped=raw.get("skipped"), converged=raw.get("converged"),
                        newton_iterations=raw.get("newton_iterations"),
                        solve_s=raw.get("timing", {}).get("solve_s"), compile_s=raw.get("timing", {}).get("compile_s"),
                        s_per_iteration=raw.get("timing", {}).get("s_per_newton_iteration"),
                        peak_rss_mib=raw.get("memory", {}).get("peak_rss_mib"),
                        max_nodal_error=raw.get("max_nodal_error"), tip=raw.get("tip"),
                        load_average=raw.get("loadavg_before_solve"))
            for steps, pred in configs:
                cmd = [sys.executable, str(HERE / "bench_solve.py"), "--one", prob, str(n), "tet4",
                       "--steps", str(steps)] + (["--predictor"] if pred else [])
                jm = _run_jaxmorph(cmd, {"JAXMORPH_CACHE_DIR": "off"})
                cache = tmp / f"cache-{prob}{n}-{steps}{pred}"
                _run_jaxmorph(cmd, {"JAXMORPH_CACHE_DIR": str(cache)})  # fills the cache
                jm_cached = _run_jaxmorph(cmd, {"JAXMORPH_CACHE_DIR": str(cache)})
                row = dict(problem=prob, n=n, dofs=mesh.n_points * 3, jaxmorph_steps=steps, jaxmorph_predictor=pred,
                           jaxmorph=jm, jaxmorph_cached=jm_cached,
                           fenicsx=peer)
                if "peak_rss_mib" in jm_cached and peer.get("peak_rss_mib"):
                    row["ratio_peak_rss_cached"] = jm_cached["peak_rss_mib"] / peer["peak_rss_mib"]
                if "solve_s" in jm_cached and peer.get("solve_s"):
                    row["ratio_solve_s_cached"] = jm_cached["solve_s"] / peer["solve_s"]
                if "solve_s" in jm and peer.get("solve_s"):
                    row["ratio_solve_s"] = jm["solve_s"] / peer["solve_s"]
                    row["ratio_iterations"] = jm["newton_iterations"] / peer["newton_iterations"]
                    row["ratio_s_per_iteration"] = jm["s_per_iteration"] / peer["s_per_iteration"]
                    if peer.get("peak_rss_mib"):
                        row["ratio_peak_rss"] = jm["peak_rss_mib"] / peer["peak_rss_mib"]
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k.startswith("ratio") or k in ("problem", "n", "dofs", "jaxmorph_steps")}), flush=True)
                atomic_write_json(args.out, dict(rows=rows, environment=environment()))


if __name__ == "__main__":
    main()
