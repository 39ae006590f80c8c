"""The run store (exact keys, run identity, one writer, no non-finite numbers) and confined file
reads (a mesh file never reads outside its folder, a pipe never blocks a reader)."""

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import jaxmorph  # noqa: F401
from jaxmorph.errors import MeshError, ParameterError
from jaxmorph.inverse.sweep import parse_grid, read_results, run_sweep, store_path, sweep_identity
from jaxmorph.io.confined import input_file, referenced_file, require_bytes
from jaxmorph.io.store import RunMismatch, RunStore, StoreBusy, StoreError, readable_key, value_key

ROOT = Path(__file__).resolve().parents[1]


def _f(th):
    return dict(f=float(np.sum(np.asarray(th) ** 2)), ok=True)


def test_points_that_differ_in_the_last_digit_are_distinct_records(tmp_path):
    names, pts = parse_grid("lR=1:1.0000000000001:3")
    assert len({value_key(p) for p in pts}) == 3
    out = tmp_path / "s.jsonl"
    recs = run_sweep(_f, names, pts, out, progress=False)
    assert len(recs) == 3 and len({r["key"] for r in read_results(out)}) == 3
    # each readable key parses back to its exact value
    for r, p in zip(recs, pts):
        assert float(r["key"].split("=")[1]) == p[0]


def test_resume_of_another_run_is_refused_naming_what_differs(tmp_path):
    names, pts = parse_grid("a=1:2:3")
    out = tmp_path / "s.jsonl"
    run_sweep(_f, names, pts, out, progress=False)
    _, other = parse_grid("a=1:2:4")
    with pytest.raises(RunMismatch, match="grid"):
        run_sweep(_f, names, other, out, resume=True, progress=False)
    with pytest.raises(RunMismatch, match="names"):
        run_sweep(_f, ["b"], pts, out, resume=True, progress=False)
    # the same run resumes: nothing recomputed, nothing duplicated
    assert run_sweep(_f, names, pts, out, resume=True, progress=False) == []
    assert len(read_results(out)) == 3
    with pytest.raises(FileExistsError):
        run_sweep(_f, names, pts, out, progress=False)


def test_one_writer_at_a_time_and_no_non_finite_records(tmp_path):
    p = tmp_path / "r.sqlite"
    ident = dict(model="m", names=["a"])
    with RunStore(p, ident) as s:
        with pytest.raises(StoreBusy, match=f"process {os.getpid()}"):
            RunStore(p, ident, resume=True)
        assert s.put_many([([1.0], dict(key="a=1.0", params={"a": 1.0}, ok=True, metrics={"f": 1.0}))]) == 1
        assert s.put_many([([1.0], dict(key="a=1.0", ok=True, metrics={"f": 2.0}))]) == 0  # kept once
        with pytest.raises(StoreError, match="non-finite"):
            s.put_many([([2.0], dict(key="a=2.0", ok=True, metrics={"f": float("nan")}))])
        assert [r["metrics"]["f"] for r in s.records()] == [1.0]  # the refused record left nothing
        s.export_csv(tmp_path / "r.csv", ["a"])
    assert (tmp_path / "r.csv").read_text().splitlines() == ["a,ok,f,reason", "1.0,1,1.0,"]
    with RunStore(p, ident, resume=True) as s:  # the lock went with the first
        assert len(s.done()) == 1
    (tmp_path / "junk.sqlite").write_bytes(b"not a database at all" * 10)
    with pytest.raises(StoreError, match="not a jaxmorph run store"):
        RunStore(tmp_path / "junk.sqlite", ident, resume=True)


_HOLD = textwrap.dedent("""
    import sys, time
    import jaxmorph
    from jaxmorph.io.store import RunStore
    from jaxmorph.inverse.sweep import sweep_identity, ModelSpec, parse_grid
    names, pts = parse_grid("lower:lR=1:1.1:2")
    with RunStore(sys.argv[1], sweep_identity(ModelSpec.of("bilayer2d"), names, pts)) as s:
        print("held", flush=True)
        time.sleep(60)
""")


def test_a_second_concurrent_sweep_is_refused_with_exit_2(tmp_path):
    out = tmp_path / "sw"
    out.mkdir()
    (tmp_path / "hold.py").write_text(_HOLD)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    holder = subprocess.Popen([sys.executable, str(tmp_path / "hold.py"), str(out / "sweep.sqlite")], env=env,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        r = subprocess.run([sys.executable, "-m", "jaxmorph.cli", "sweep", "--model", "bilayer2d", "--grid",
                            "lR=1:1.1:2", "--workers", "0", "--out", str(out), "--resume"], env=env,
                           capture_output=True, text=True, timeout=300)
    finally:
        holder.kill()
        holder.wait()
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "being written by process" in lines[0] and "Traceback" not in r.stderr


def test_store_identity_names_model_options_and_values():
    from jaxmorph.inverse.sweep import ModelSpec

    names, pts = parse_grid("lz=1:1.2:3")
    a = sweep_identity(ModelSpec.of("stomach3d", resolution="coarse"), ["left:lz"], pts)
    b = sweep_identity(ModelSpec.of("stomach3d", {"right:lz": 1.1}, resolution="coarse"), ["left:lz"], pts)
    assert a["model"] != b["model"] and a["grid"] == b["grid"]
    assert readable_key(["a", "b"], [0.1, 1.0]) == "a=0.1;b=1.0"


# -- confined reads ---------------------------------------------------------------------------
_XDMF = """<?xml version="1.0"?>
<Xdmf Version="3.0"><Domain><Grid Name="mesh" GridType="Uniform">
<Topology TopologyType="Triangle" NumberOfElements="2"><DataItem Dimensions="2 3" NumberType="Int" Format="XML">
0 1 2 1 3 2</DataItem></Topology>
<Geometry GeometryType="XY"><DataItem Dimensions="4 2" NumberType="Float" Precision="8" Format="Binary">{ref}</DataItem>
</Geometry></Grid></Domain></Xdmf>
"""


def _xdmf(folder: Path, ref: str) -> Path:
    p = folder / "m.xdmf"
    p.write_text(_XDMF.format(ref=ref))
    return p


def test_xdmf_binary_data_must_lie_in_the_files_folder_and_hold_its_bytes(tmp_path):
    from jaxmorph.mesh import read_mesh

    pts = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    pts.tofile(tmp_path / "pts.bin")
    m = read_mesh(_xdmf(tmp_path, "pts.bin"))
    np.testing.assert_array_equal(m.points, pts)
    outside = tmp_path.parent / f"{tmp_path.name}_outside.bin"
    pts.tofile(outside)
    for ref, why in ((str(outside), "absolute path"), (f"../{outside.name}", "leaves its folder")):
        with pytest.raises(MeshError, match=why):
            read_mesh(_xdmf(tmp_path, ref))
    (tmp_path / "link.bin").symlink_to(outside)
    with pytest.raises(MeshError, match="outside its folder"):
        read_mesh(_xdmf(tmp_path, "link.bin"))
    pts[:3].tofile(tmp_path / "short.bin")  # 48 of the 64 bytes the Dimensions declare
    with pytest.raises(MeshError, match="holds 48 bytes, but its declared shape needs 64"):
        read_mesh(_xdmf(tmp_path, "short.bin"))
    (tmp_path / "dir.bin").mkdir()
    with pytest.raises(MeshError, match="is a folder"):
        read_mesh(_xdmf(tmp_path, "dir.bin"))


def test_a_named_pipe_is_refused_at_once_not_read(tmp_path):
    from jaxmorph.inverse.targets import load_target
    from jaxmorph.mesh import read_mesh

    for name in ("m.vtu", "t.csv", "m.toml"):
        os.mkfifo(tmp_path / name)
    t0 = time.perf_counter()
    with pytest.raises(MeshError, match="named pipe"):
        read_mesh(tmp_path / "m.vtu")
    with pytest.raises(ParameterError, match="named pipe"):
        load_target(tmp_path / "t.csv")
    from jaxmorph.models import load_model_file

    with pytest.raises(ParameterError, match="named pipe"):
        load_model_file(tmp_path / "m.toml")
    assert time.perf_counter() - t0 < 5
    os.mkfifo(tmp_path / "pts.bin")
    with pytest.raises(MeshError, match="named pipe"):
        read_mesh(_xdmf(tmp_path, "pts.bin"))


def test_confined_helpers(tmp_path):
    base = tmp_path / "a.xdmf"
    base.write_text("")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "d.h5").write_bytes(b"x" * 10)
    assert referenced_file(base, "sub/d.h5", "data") == tmp_path / "sub" / "d.h5"
    for ref in ("", "/etc/passwd", "~/x", "sub/../../x"):
        with pytest.raises(ParameterError):
            referenced_file(base, ref, "data")
    require_bytes(tmp_path / "sub" / "d.h5", 10, "data")
    with pytest.raises(ParameterError, match="from byte 4"):
        require_bytes(tmp_path / "sub" / "d.h5", 8, "data", offset=4)
    with pytest.raises(ParameterError, match="does not exist"):
        input_file(tmp_path / "nope")
    assert json.loads(json.dumps(str(store_path(tmp_path / "s.jsonl")))).endswith("s.sqlite")


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_mid_sweep_stops_cleanly_and_resume_completes_it(tmp_path, sig, code):
    """SIGINT / SIGTERM while points are being solved: exit 130 / 143 with one line, no traceback,
    no crash, no temporary file; the stored points survive and --resume adds the rest once."""
    import signal

    out = tmp_path / "sw"
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAXMORPH_CACHE_DIR=str(tmp_path / "xla"))
    cmd = [sys.executable, "-m", "jaxmorph.cli", "sweep", "--model", "bilayer2d", "--grid", "lh=1.0:1.3:40",
           "--workers", "0", "--chunk", "2", "--out", str(out)]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while time.time() - t0 < 240 and len(read_results(out / "sweep.jsonl")) < 4:
        time.sleep(0.05)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err[-2000:]
    assert "Traceback" not in err and err.strip().splitlines()[-1].endswith("interrupted" if code == 130 else "terminated")
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")]
    n = len(read_results(out / "sweep.jsonl"))
    assert 4 <= n < 40
    r = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    keys = [x["key"] for x in read_results(out / "sweep.jsonl")]
    assert len(keys) == 40 and len(set(keys)) == 40
