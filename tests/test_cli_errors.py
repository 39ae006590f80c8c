"""Bad input through the ``jaxmorph`` command and the Python API: one line naming the input and
the problem, the documented exit code (2 refused, 1 failed run, 130 interrupted), nothing
evaluated as code, nothing expensive done first; resumes that survive corrupt results; output
files readable as the umask says, temporaries that cannot be taken for results.

The command is called in-process (``jaxmorph.cli.main``); a few end-to-end checks use a
subprocess. Every refused command line is checked to fail before any mesh, model or solve."""

import ast
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import jaxmorph.inverse.cli
import jaxmorph.inverse.sweep
import jaxmorph  # noqa: F401
from jaxmorph import cli
from jaxmorph.cli import main
from jaxmorph.errors import ConvergenceError, ParameterError
from jaxmorph.io import atomic_write_json, atomic_write_text, read_json_record
from jaxmorph.io.atomic import atomic_path, is_temporary, temporary_name
from jaxmorph.io.parse import parse_number
from jaxmorph.scenarios import stomach
from jaxmorph.scenarios.stomach import run2d as s2
from jaxmorph.scenarios.stomach import run3d as s3
from jaxmorph.scenarios.lung import run as lr
from jaxmorph.scenarios.lung.model import LungParams

ROOT = Path(__file__).resolve().parents[1]


def _fail(what):
    def f(*a, **k):
        pytest.fail(f"{what} before the input was checked")

    return f


@pytest.fixture(autouse=True)
def _quiet_and_cheap(monkeypatch, tmp_path):
    """No persistent compilation cache, no inherited solver choice, relative outputs in tmp."""
    monkeypatch.setattr(cli, "_enable_cache", lambda: None)
    monkeypatch.delenv("JAXMORPH_LINEAR_SOLVER", raising=False)
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def no_work(monkeypatch):
    """Anything expensive fails the test: the refusal must come first."""
    monkeypatch.setattr(s3, "stomach3d", _fail("the 3D model was built"))
    monkeypatch.setattr("jaxmorph.models.stomach3d", _fail("the 3D model was built"))
    monkeypatch.setattr("jaxmorph.scenarios.stomach.model.tube_mesh", _fail("the 3D mesh was built"))
    monkeypatch.setattr(stomach, "Stomach2DModel", _fail("the 2D model was built"))
    monkeypatch.setattr(lr, "flux_on_shell", _fail("the lung transport was solved"))
    monkeypatch.setattr(lr, "LungModel", _fail("the lung shell was built"))
    # the inverse commands build their model (a bilayer here: no solve) to check names against it
    monkeypatch.setattr(sys.modules["jaxmorph.inverse.fit"], "fit", _fail("the fit was started"))
    monkeypatch.setattr(sys.modules["jaxmorph.inverse.sensitivity"], "sensitivity_matrix",
                        _fail("the sensitivity was started"))
    monkeypatch.setattr(jaxmorph.inverse.sweep, "run_sweep", _fail("the sweep was started"))
    monkeypatch.setattr("jaxmorph.verify.run_verification", _fail("the verification was started"))


def run(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ----------------------------------------------------------------------------------------------
# the corpus of refused command lines: exit 2, one line naming the input, before any work
# ----------------------------------------------------------------------------------------------
FIT = ["fit", "--model", "bilayer2d", "--params", "lower:lR,lh", "--target", "{target}", "--out", "{tmp}/fit"]
SWEEP = ["sweep", "--model", "bilayer2d", "--grid", "lR=0.9:1.1:3", "--out", "{tmp}/sweep"]
SENS = ["sensitivity", "--model", "bilayer2d", "--out", "{tmp}/sens"]
S3 = ["stomach3d", "--out", "{tmp}/s3"]
S2 = ["stomach2d", "--out", "{tmp}/s2"]
LUNG = ["lung", "--out", "{tmp}/lung"]

REFUSED = [
    # stomach3d: --lambdas is read by a strict parser, never evaluated
    (S3 + ["--lambdas", '__import__("os").system("touch {tmp}/X"),1,1'], ["--lambdas", "__import__"]),
    (S3 + ["--lambdas", '__import__("os").system("touch {tmp}/X")'], ["--lambdas", "__import__"]),
    (S3 + ["--lambdas", "9**9**9,1,1"], ["--lambdas", "'9**9**9'"]),
    (S3 + ["--lambdas", "1,1"], ["--lambdas", "'1,1'"]),
    (S3 + ["--lambdas", "1,1,1,1"], ["--lambdas", "'1,1,1,1'"]),
    (S3 + ["--lambdas", "1,0,1"], ["--lambdas", "λh", "'0'"]),
    (S3 + ["--lambdas", "1,1,-1.2"], ["--lambdas", "λz", "'-1.2'"]),
    (S3 + ["--lambdas", "nan,1,1"], ["--lambdas", "'nan'"]),
    (S3 + ["--lambdas", "1,inf,1"], ["--lambdas", "'inf'"]),
    (S3 + ["--lambdas", "1e999,1,1"], ["--lambdas", "'1e999'"]),
    (S3 + ["--lambdas", "1/0,1,1"], ["--lambdas", "'1/0'"]),
    (S3 + ["--lambdas", "sqrt(-1),1,1"], ["--lambdas", "'sqrt(-1)'"]),
    (S3 + ["--lambdas", "1,,1"], ["--lambdas", "'1,,1'"]),
    (S3 + ["--lambdas", "1.2*1,1,1"], ["--lambdas", "'1.2*1'"]),
    (S3 + ["--lambdas", "exp(1),1,1"], ["--lambdas", "'exp(1)'"]),
    (S3 + ["--nu", "0.5"], ["--nu", "0.5"]),
    (S3 + ["--nu", "-1.5"], ["--nu", "-1.5"]),
    (S3 + ["--nu", "nan"], ["--nu", "nan"]),
    (S3 + ["--nu", "abc"], ["--nu", "abc"]),
    (S3 + ["--resolution", "huge"], ["resolution", "'huge'"]),
    (S3 + ["--scenario", "fig9"], ["scenario", "'fig9'"]),
    (S3 + ["--scenario", "fig4.22,"], ["scenario", "''"]),
    (S3 + ["--frames", "polar"], ["--frames", "polar"]),
    (S3 + ["--material", "rubber"], ["--material", "rubber"]),
    (S3 + ["--out", "{file}"], ["--out", "{file}", "not a folder"]),
    (S3 + ["--out", "{file}/sub"], ["--out", "{file}", "is a file"]),
    (S3 + ["--out", "{unwritable}"], ["--out", "{unwritable}", "cannot write"]),
    # stomach2d
    (S2 + ["--nu", "0.7"], ["--nu", "0.7"]),
    (S2 + ["--nu", "1/0"], ["--nu", "1/0"]),
    (S2 + ["--study", "nope"], ["--study", "nope"]),
    (S2 + ["--resolution", "x"], ["resolution", "'x'"]),
    (S2 + ["--out", "{file}"], ["--out", "{file}"]),
    # lung
    (LUNG + ["--beta", "nan"], ["--beta", "nan"]),
    (LUNG + ["--beta=-1e999"], ["--beta", "-1e999"]),
    (LUNG + ["--nu", "0.5"], ["--nu", "0.5"]),
    (LUNG + ["--L", "-5"], ["--L", "-5"]),
    (LUNG + ["--thickness", "0"], ["--thickness", "'0'"]),
    (LUNG + ["--case", "5"], ["--case", "5"]),
    (LUNG + ["--case", "one"], ["--case", "one"]),
    (LUNG + ["--lumen-axes", "1,2,3"], ["--lumen-axes", "'1,2,3'"]),
    (LUNG + ["--lumen-axes", "a,b"], ["--lumen-axes", "'a'"]),
    (LUNG + ["--lumen-axes=-1,2"], ["--lumen-axes", "'-1,2'"]),
    (LUNG + ["--area-ratio", "0.5"], ["area_ratio", "0.5"]),
    (LUNG + ["--roi-aspect", "0.5"], ["roi_aspect", "0.5"]),
    (LUNG + ["--resolution", "x"], ["resolution", "'x'"]),
    (LUNG + ["--out", "{file}"], ["--out", "{file}"]),
    # verify
    (["verify", "--case", "nope", "--out", "{tmp}/v"], ["verification case 'nope'", "square", "strip_arc"]),
    (["verify", "--out", "{file}"], ["--out", "{file}"]),
    # fit
    (["fit", "--model", "bilayer2d", "--params", "lower:lR,lh", "--target", "{tmp}/missing.csv", "--out", "{tmp}/f"],
     ["missing.csv", "does not exist"]),
    (FIT + ["--lr", "0"], ["--lr"]),
    (FIT + ["--lr", "nan"], ["--lr", "nan"]),
    (FIT + ["--max-steps", "0"], ["--max-steps"]),
    (FIT + ["--starts", "0"], ["--starts"]),
    (FIT + ["--starts", "1.5"], ["--starts", "1.5"]),
    (FIT + ["--params", "left:foo"], ["'left:foo'", "lower:lR"]),
    (FIT + ["--params", "upper:lz", "--start", "upper:lz=0"], ["upper:lz", "> 0"]),
    (FIT + ["--start", "lower:lz=1.1"], ["--start", "lower:lz", "--set"]),
    (FIT + ["--set", "all:nu=0.5"], ["all:nu", "(-1, 0.5)"]),
    (FIT + ["--set", "nu"], ["--set", "'nu'", "NAME=VALUE"]),
    (FIT + ["--start", "lower:lh=x"], ["--start", "lower:lh"]),
    (SENS + ["--at", "lower:lh"], ["--at", "NAME=VALUE"]),
    (FIT + ["--model", "nope"], ["--model", "'nope'"]),
    (FIT + ["--bounds", "nan", "2"], ["--bounds", "nan"]),
    (FIT + ["--bounds", "2", "1"], ["bounds", "(2.0, 1.0)"]),
    (FIT + ["--method", "newton"], ["--method", "newton"]),
    (FIT[:-1] + ["{file}"], ["--out", "{file}"]),
    (FIT + ["--model", "stomach3d", "--resolution", "x"], ["resolution", "'x'"]),
    # fit: the shape target's options
    (FIT + ["--align", "rigid"], ["--align", "shape targets"]),
    (FIT + ["--sigma", "0.1"], ["--sigma", "shape targets"]),
    (FIT + ["--align", "affine"], ["--align", "affine"]),
    (FIT + ["--distance", "hausdorff"], ["--distance", "hausdorff"]),
    (FIT + ["--sigma", "0"], ["--sigma", "'0'"]),
    (FIT + ["--sigma", "nan"], ["--sigma", "nan"]),
    (FIT + ["--voxel-size", "0"], ["--voxel-size", "'0'"]),
    (FIT + ["--voxel-size", "1,2"], ["--voxel-size", "'1,2'"]),
    (FIT + ["--subdivision", "0"], ["--subdivision"]),
    (FIT + ["--mirror", "both"], ["--mirror", "both"]),
    (FIT + ["--bands", "cells"], ["--bands", "--field"]),
    (FIT + ["--smooth", "10"], ["--smooth", "--field"]),
    (FIT + ["--smooth", "-1"], ["--smooth", "'-1'"]),
    # sweep
    (SWEEP + ["--grid", "lr=1:2"], ["grid axis", "'lr=1:2'", "START:STOP:N"]),
    (SWEEP + ["--grid", "foo=1:2:3"], ["unknown parameter", "'foo'"]),
    (SWEEP + ["--grid", "lz=0:1:3"], ["lower:lz", "> 0"]),
    (SWEEP + ["--grid", "right:lz=1:1.1:2"], ["'right:lz'", "lower:lz"]),
    (SWEEP + ["--grid", "lz=1:2:x"], ["'lz=1:2:x'"]),
    (SWEEP + ["--threads", "0"], ["--threads"]),
    (SWEEP + ["--workers", "-1"], ["--workers", "-1"]),
    (SWEEP + ["--chunk", "0"], ["--chunk"]),
    (SWEEP + ["--workers", "two"], ["--workers", "two"]),
    (SWEEP[:-1] + ["{file}"], ["--out", "{file}"]),
    # sensitivity
    (SENS + ["--scenario", "nope"], ["scenario", "'nope'"]),
    (SENS + ["--fd-column", "7"], ["--fd-column", "7"]),
    (SENS + ["--at", "lower:lh=-1"], ["lower:lh", "> 0"]),
    (SENS + ["--params", "lower:lh", "--at", "bogus:lh=1"], ["'bogus:lh'"]),
    (SENS + ["--fd-column", "x"], ["--fd-column", "x"]),
    (SENS + ["--model", "stomach3d", "--resolution", "x"], ["resolution", "'x'"]),
    (SENS[:-1] + ["{file}"], ["--out", "{file}"]),
    # the command line itself
    ([], ["command"]),
    (["nope"], ["'nope'"]),
    (["stomach3d", "--bogus"], ["--bogus"]),
    (["fit", "--out", "{tmp}/f"], ["--target"]),
]


def _unwritable(tmp_path) -> Path:
    """A folder in which no file can be created, even by root (sysfs), or a chmod-ed one."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o500)
        return d
    for d in (Path("/sys/kernel"), Path("/proc/sys")):
        try:
            fd = os.open(d / ".jaxmorph-probe", os.O_CREAT | os.O_WRONLY, 0o600)
        except OSError:
            if d.is_dir():
                return d
            continue
        os.close(fd)
        os.unlink(d / ".jaxmorph-probe")
    pytest.skip("no unwritable folder for root here")


def _fill(items, tmp_path, target):
    f = tmp_path / "a_file.txt"
    f.write_text("not a folder\n")
    subs = {"{tmp}": str(tmp_path), "{file}": str(f), "{target}": str(target)}
    out = []
    for s in items:
        if "{unwritable}" in s:
            s = s.replace("{unwritable}", str(_unwritable(tmp_path)))
        for k, v in subs.items():
            s = s.replace(k, v)
        out.append(s)
    return out


@pytest.fixture
def target(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("metric,value\ntip_deflection,0.1\n")
    return p


@pytest.mark.parametrize("argv, names", REFUSED, ids=[" ".join(a[:1] + a[3:] if a else ["(none)"])[:60]
                                                      for a, _ in REFUSED])
def test_refused_command_line(capsys, tmp_path, no_work, target, argv, names):
    argv = _fill(argv, tmp_path, target)
    names = _fill(names, tmp_path, target)
    t0 = time.perf_counter()
    rc, out, err = run(capsys, argv)
    assert time.perf_counter() - t0 < 10
    assert rc == 2, (rc, out, err)
    line = one_line(err)
    cmd = argv[0] if argv and argv[0] in cli.build_parser()._subparsers._group_actions[0].choices else ""
    assert line.startswith(f"jaxmorph {cmd}".strip() + ": error: "), line
    for n in names:
        assert n in line, (n, line)
    assert not (tmp_path / "X").exists()


def test_lambdas_payloads_are_refused_at_once_and_never_run(tmp_path):
    marker = tmp_path / "X"
    for text in (f'__import__("os").system("touch {marker}"),1,1', "9**9**9,1,1", "(9**9)**(9**9),1,1",
                 "[x for x in ()],1,1", "().__class__,1,1", "1" * 10000 + ",1,1"):
        t0 = time.perf_counter()
        with pytest.raises(ParameterError, match="--lambdas"):
            stomach.parse_lambdas(text)
        assert time.perf_counter() - t0 < 1.0, text[:40]
    assert not marker.exists()


def test_linear_solver_from_the_environment_is_checked_at_start(capsys, tmp_path, monkeypatch, no_work):
    monkeypatch.setenv("JAXMORPH_LINEAR_SOLVER", "bogus")
    for argv in (["stomach3d", "--out", str(tmp_path / "o")], ["verify", "--out", str(tmp_path / "v")]):
        rc, out, err = run(capsys, argv)
        assert rc == 2
        line = one_line(err)
        assert "JAXMORPH_LINEAR_SOLVER" in line and "'bogus'" in line and "superlu" in line
    from jaxmorph.solve import pattern

    monkeypatch.setitem(pattern._PROCESS_DEFAULT, "name", None)  # restored after the test
    monkeypatch.setenv("JAXMORPH_LINEAR_SOLVER", "superlu")  # a known one passes this check ...
    cli.check_environment()
    assert pattern.default_backend_name() == "superlu"  # ... and becomes the process's Auto() choice


def test_sweep_output_that_exists_is_refused_without_resume(capsys, tmp_path, no_work):
    (tmp_path / "sw").mkdir()
    (tmp_path / "sw" / "sweep.jsonl").write_text("")
    rc, out, err = run(capsys, ["sweep", "--model", "bilayer2d", "--grid", "lR=0.9:1.1:3", "--out", str(tmp_path / "sw")])
    assert rc == 2
    line = one_line(err)
    assert "sweep.jsonl" in line and "--resume" in line


def test_lung_beta_that_makes_growth_negative_fails_before_the_shell(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(lr, "LungModel", _fail("the lung shell was built"))
    rc, out, err = run(capsys, ["lung", "--beta", "-100", "--out", str(tmp_path / "l"), "--no-plot"])
    assert rc == 1  # judged once the flux is known: a failed run
    line = one_line(err)
    assert "--beta -100" in line and "≤ 0" in line and "β must lie in" in line


# ----------------------------------------------------------------------------------------------
# the boundary: what is one line, what keeps its traceback
# ----------------------------------------------------------------------------------------------
def _command_raising(monkeypatch, exc, start=True):
    def cmd(args):
        if start:
            cli.start_run(args)
        raise exc() if callable(exc) and not isinstance(exc, BaseException) else exc

    monkeypatch.setattr(cli, "_cmd_verify", cmd)


def _raised(run):
    """The exception that running the compiled ``run()`` raises."""
    try:
        run().block_until_ready()
    except Exception as e:  # noqa: BLE001
        return e
    pytest.fail("no error")


def _callback_error(exc):
    import jax
    import jax.numpy as jnp

    def cb(x):
        raise exc

    return _raised(lambda: jax.jit(lambda x: jax.pure_callback(cb, jax.ShapeDtypeStruct((), jnp.float64), x))(1.0))


_HOSTCALL_RAISES: list = []  # the registered target raises the exception of the current case


def _hostcall_error(exc):
    import jax
    import jax.numpy as jnp

    from jaxmorph.solve import hostcall

    def target(args, rets, attrs):
        raise _HOSTCALL_RAISES[-1]

    _HOSTCALL_RAISES.append(exc)
    hostcall.register("jaxmorph_test_cli_raise", target)  # once per process: later cases reuse it
    out = jax.ShapeDtypeStruct((), jnp.float64)
    return _raised(lambda: jax.jit(lambda x: hostcall.call("jaxmorph_test_cli_raise", out, x))(1.0))


def _equinox_error():
    import equinox as eqx
    import jax.numpy as jnp

    @eqx.filter_jit
    def f(x):
        return eqx.error_if(x, x < 0, "equilibrium: the Newton solve did not converge at t = 0.5")

    return _raised(lambda: f(jnp.array(-1.0)))


@pytest.mark.parametrize("make, names", [
    (lambda: ConvergenceError("stomach3d scenario fig4.22: Newton stalled at t = 0.5"), ["fig4.22", "t = 0.5"]),
    (lambda: PermissionError(13, "Permission denied", "/data/out/result.json"), ["/data/out/result.json",
                                                                               "Permission denied"]),
    (lambda: FileExistsError("out/sweep.jsonl exists: pass --resume"), ["out/sweep.jsonl"]),
    (lambda: NotADirectoryError(20, "Not a directory", "out/a_file/x"), ["out/a_file/x"]),
    (lambda: IsADirectoryError(21, "Is a directory", "out/result.json"), ["out/result.json"]),
    (lambda: json.JSONDecodeError("Expecting value", "{", 1), ["invalid JSON"]),
    (lambda: b"\xff".decode("utf-8"), ["utf-8", "byte 0"]),
    (lambda: _callback_error(ValueError("unknown linear solver 'bogus'; available here: ['superlu']")),
     ["unknown linear solver 'bogus'"]),
    (lambda: _hostcall_error(ValueError("no live sparsity pattern 0123abcd")), ["no live sparsity pattern 0123abcd"]),
    (lambda: _equinox_error(), ["equilibrium: the Newton solve did not converge at t = 0.5"]),
], ids=["convergence", "permission", "exists", "notadir", "isadir", "json", "utf8", "callback", "hostcall",
        "equinox"])
def test_failed_run_is_one_line_exit_1(capsys, monkeypatch, make, names):
    try:
        exc = make()
    except Exception as e:  # noqa: BLE001 - the UnicodeDecodeError
        exc = e
    _command_raising(monkeypatch, exc)
    rc, out, err = run(capsys, ["verify"])
    assert rc == 1
    line = one_line(err)
    assert line.startswith("jaxmorph verify: error: ")
    for n in names:
        assert n in line, (n, line)
    assert "CpuCallback" not in line and "INTERNAL" not in line and "host call failed" not in line


def test_debug_shows_the_traceback_before_or_after_the_command(capsys, monkeypatch, tmp_path):
    _command_raising(monkeypatch, ConvergenceError("no convergence"))
    for argv in (["--debug", "verify"], ["verify", "--debug"]):
        with pytest.raises(ConvergenceError, match="no convergence"):
            main(argv)
    # and a refused command line raises its ParameterError too
    monkeypatch.undo()
    monkeypatch.setattr(cli, "_enable_cache", lambda: None)
    with pytest.raises(ParameterError, match="nope"):
        main(["--debug", "verify", "--case", "nope", "--out", str(tmp_path / "v")])


@pytest.mark.parametrize("make", [lambda: TypeError("unsupported operand"), lambda: KeyError("x"),
                                  lambda: _callback_error(TypeError("a bug in a callback"))],
                         ids=["TypeError", "KeyError", "TypeError-in-callback"])
def test_programming_errors_keep_their_traceback(monkeypatch, make):
    exc = make()
    _command_raising(monkeypatch, exc)
    with pytest.raises(type(exc)):
        main(["verify"])


def test_interrupt_is_exit_130_without_traceback(capsys, monkeypatch):
    _command_raising(monkeypatch, KeyboardInterrupt())
    rc, out, err = run(capsys, ["verify"])
    assert rc == 130
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 1


def test_error_before_the_run_starts_is_exit_2(capsys, monkeypatch):
    _command_raising(monkeypatch, ParameterError("--thing 3: out of range"), start=False)
    rc, out, err = run(capsys, ["verify"])
    assert rc == 2 and "--thing 3" in one_line(err)


def test_help_is_exit_0(capsys):
    assert main(["--help"]) == 0
    assert "Exit codes" in capsys.readouterr().out


def test_end_to_end_exit_code_and_one_line(tmp_path):
    env = dict(os.environ, JAXMORPH_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("JAXMORPH_LINEAR_SOLVER", None)
    p = subprocess.run([sys.executable, "-m", "jaxmorph.cli", "stomach3d", "--nu", "0.5", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "--nu" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "jaxmorph.cli", "--debug", "verify", "--case", "nope", "--out",
                        str(tmp_path / "v")], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert p.returncode == 1 and "Traceback" in p.stderr and "ParameterError" in p.stderr


# ----------------------------------------------------------------------------------------------
# the API: the same checks, before the model is built
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, value", [("1/1.2", 1 / 1.2), ("sqrt(1.2)", 1.2**0.5), ("1/sqrt(1.2)", 1.2**-0.5),
                                         ("1e-3", 1e-3), ("-2", -2.0), (".5", 0.5), (" 3 ", 3.0)])
def test_number_parser_reads_numbers_and_fractions(text, value):
    assert parse_number(text) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("text", ["inf", "nan", "1e999", "1/0", "2*3", "2**3", "0x10", "1_000", "", "sqrt 2",
                                  "sqrt(2", "1/", "abs(1)", "True", "1,2"])
def test_number_parser_refuses_anything_else_naming_it(text):
    with pytest.raises(ParameterError) as e:
        parse_number(text, "--x")
    assert "--x" in str(e.value) and (repr(text.strip()) in str(e.value) or "empty" in str(e.value))


def test_api_runners_check_params_and_out_dir_before_building(tmp_path, monkeypatch, no_work):
    f = tmp_path / "a_file"
    f.write_text("x")
    with pytest.raises(ParameterError, match="nu = 0.5"):
        s3.run_many(["fig4.22"], stomach.Stomach3DParams(nu=0.5), out_dir=tmp_path / "o", progress=None)
    with pytest.raises(ParameterError, match=f"{f}.*not a folder"):
        s3.run_many(["fig4.22"], stomach.Stomach3DParams(), out_dir=f, progress=None)
    with pytest.raises(ParameterError, match="E_liver"):
        s2.run_study("lambda", stomach.Stomach2DParams(E_liver=-1.0), out_dir=tmp_path / "o2", progress=None)
    with pytest.raises(ParameterError, match=f"{f}.*not a folder"):
        s2.run_study("lambda", stomach.Stomach2DParams(), out_dir=f, progress=None)
    with pytest.raises(ParameterError, match=f"{f}.*not a folder"):
        lr.run_many([LungParams()], f, say=lambda s: None)
    monkeypatch.undo()
    from jaxmorph.verify import run_verification

    with pytest.raises(ParameterError, match="'nope'.*known: square"):
        run_verification(tmp_path / "v", cases=["nope"], progress=lambda s: None)


def test_no_module_calls_eval_exec_or_compile():
    bad = []
    for top in ("jaxmorph", "inverse"):
        for path in sorted((ROOT / top).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if not isinstance(node, ast.Call):
                    continue
                f = node.func
                name = f.id if isinstance(f, ast.Name) else (
                    f.attr if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name)
                    and f.value.id in ("builtins", "__builtins__") else None)
                if name in ("eval", "exec", "compile"):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}()")
    assert not bad, "\n".join(bad)


# ----------------------------------------------------------------------------------------------
# resume on corrupt results: the run is done again, with a one-line note, never a traceback
# ----------------------------------------------------------------------------------------------
def _corruptions(good: dict, drop: str):
    text = json.dumps(good)
    missing = {k: v for k, v in good.items() if k != drop}
    return {"truncated": text[: len(text) // 2].encode(), "empty": b"", "not-a-dict": b"[1, 2, 3]",
            "missing-key": json.dumps(missing).encode(), "not-utf8": b"\xff\xfe" + text.encode()[2:],
            "wrong-type": json.dumps(dict(good, **{drop: "many"})).encode()}


def _s3_record(sc, params):
    return dict(scenario=sc.name, lambdas=list(sc.lambdas), lambda_R=sc.lambdas[0], lambda_h=sc.lambdas[1],
                lambda_z=sc.lambdas[2], bending_angle_deg=5.0, width_ratios=dict(endoderm=0.9, mesoderm=1.0, wall=0.95),
                model_bending="anticipated", thesis_bending=sc.thesis_bending, iterations=7, seconds=1.0,
                converged=True, params=params.to_dict())


@pytest.mark.parametrize("kind", ["truncated", "empty", "not-a-dict", "missing-key", "not-utf8", "wrong-type"])
def test_stomach3d_resume_recomputes_a_corrupt_result(tmp_path, kind):
    params = stomach.Stomach3DParams()
    sc = stomach.SCENARIOS["fig4.22"]
    good = _s3_record(sc, params)
    (tmp_path / sc.name).mkdir()
    (tmp_path / sc.name / "result.json").write_bytes(_corruptions(good, "bending_angle_deg")[kind])
    calls, notes = [], []

    def fake_run(scenario, model, out_dir=None, **kw):
        calls.append(scenario.name)
        atomic_write_json(Path(out_dir) / scenario.name / "result.json", good)
        return dict(good)

    orig = s3.run_scenario
    s3.run_scenario = fake_run
    try:
        recs = s3.run_many([sc], params, out_dir=tmp_path, resume=True, progress=notes.append, model=object())
        assert calls == ["fig4.22"] and recs[0]["bending_angle_deg"] == 5.0
        assert any("previous result unusable" in n and "result.json" in n for n in notes), notes
        # the rewritten result is reused by the next resume
        calls.clear()
        s3.run_many([sc], params, out_dir=tmp_path, resume=True, progress=notes.append, model=object())
        assert calls == []
    finally:
        s3.run_scenario = orig


def _s2_record(case, params, n):
    return dict(case=case.name, label=case.label, grow=dict(case.grow), thesis=case.thesis, curvature_per_um=1e-3,
                turning_angle_deg=2.0, left_wall_curvature_change=0.1, right_wall_curvature_change=0.0,
                width_ratios=dict(endoderm=1.0, mesoderm=1.1), area_ratio=1.02, max_principal_stress_Pa=3.0,
                iterations=5, seconds=0.1, converged=True, study="lambda", params=params.to_dict(),
                u=np.zeros((n, 2)).tolist())


@pytest.mark.parametrize("kind", ["truncated", "not-a-dict", "missing-key", "not-utf8", "bad-u"])
def test_stomach2d_resume_recomputes_a_corrupt_result(tmp_path, monkeypatch, kind):
    params = stomach.Stomach2DParams()
    n = 10
    model = SimpleNamespace(mesh=SimpleNamespace(n_points=n, dim=2, cell_type="tri6"), align_nodes=None)
    cases = stomach.resolve_study("lambda")
    good = _s2_record(cases[0], params, n)
    bad = _corruptions(good, "turning_angle_deg")
    bad["bad-u"] = json.dumps(dict(good, u=[[0.0, 0.0]])).encode()
    d = tmp_path / "lambda" / cases[0].name
    d.mkdir(parents=True)
    (d / "result.json").write_bytes(bad[kind])
    calls, notes = [], []

    def fake_case(case, model, progress=None, opts=None):
        calls.append(case.name)
        rec = _s2_record(case, params, n)
        rec.pop("u")
        return rec, None, SimpleNamespace(u=np.zeros((n, 2)), summary=lambda: {})

    monkeypatch.setattr(s2, "run_case", fake_case)
    monkeypatch.setattr(s2, "write_solution", lambda *a, **k: None)
    monkeypatch.setattr(s2, "solution_fields", lambda p, u: {"first_principal_stress": np.zeros(1)})
    recs = s2.run_study("lambda", params, out_dir=tmp_path, plot=False, progress=notes.append, resume=True,
                        model=model)
    assert calls == [c.name for c in cases] and len(recs) == 3
    assert any("previous result unusable" in m and "result.json" in m for m in notes), notes


def _lung_record(p):
    return dict(name=lr.run_name(p.geometry), inputs=p.to_dict(), status="ok", flux_pattern="single spot",
                flux_dip=0.0, azimuthal_contrast=0.01, seconds=1.0, tip_extension_um=1.0)


@pytest.mark.parametrize("kind", ["truncated", "not-a-dict", "missing-key", "not-utf8"])
def test_lung_resume_recomputes_a_corrupt_result_and_summary(tmp_path, monkeypatch, kind):
    p = LungParams()
    good = json.loads(json.dumps(_lung_record(p)))
    d = tmp_path / good["name"]
    d.mkdir()
    (d / "result.json").write_bytes(_corruptions(good, "flux_pattern")[kind])
    (tmp_path / "summary.json").write_bytes(_corruptions({"transitions": {"case1_phi15": {"L_star": 1}}},
                                                         "transitions")[kind])
    calls, notes = [], []
    monkeypatch.setattr(lr, "run_one", lambda params, out_dir, plot=True, say=None: calls.append(1) or dict(good))
    monkeypatch.setattr(lr, "transition_L", lambda g, res: calls.append(2) or dict(L_star=None, below="single spot",
                                                                                  above="single spot"))
    recs, tr = lr.run_many([p], tmp_path, resume=True, say=notes.append, transitions=True)
    assert calls == [1, 2] and recs[0]["status"] == "ok" and tr["case1_phi15"]["L_star"] is None
    assert any("previous result unusable" in m for m in notes), notes
    assert "case1_L20_phi15" in lr.format_table(recs, tr)


def test_sweep_resume_over_lines_without_key_non_utf8_and_truncated(capsys, tmp_path):
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.jsonl").write_bytes(b'{"params": {"lR": 1.0}, "ok": true}\n\xff\xfe not utf-8\n[1, 2]\n{"key": "tru')
    rc, so, err = run(capsys, ["sweep", "--model", "bilayer2d", "--grid", "lR=1:1.1:2", "--workers", "0",
                               "--out", str(out), "--resume"])
    assert rc == 0 and "Traceback" not in err, err
    recs = [json.loads(ln) for ln in (out / "sweep.jsonl").read_text().splitlines()]
    assert [r["key"] for r in recs] == ["lower:lR=1.0", "lower:lR=1.1"] and all(r["ok"] for r in recs)


def test_read_json_record_names_the_file_and_the_problem(tmp_path):
    f = tmp_path / "r.json"
    for raw, why in [(b'{"a": 1', "not valid JSON"), (b"\xff", "not UTF-8"), (b"3", "not an object"),
                     (b'{"b": 1}', "lacks 'a'"), (b'{"a": true}', "bool, not int")]:
        f.write_bytes(raw)
        obj, msg = read_json_record(f, {"a": int})
        assert obj is None and str(f) in msg and why in msg, msg
    assert read_json_record(tmp_path / "none.json")[1].endswith("does not exist")


# ----------------------------------------------------------------------------------------------
# the atomic writer: modes as the umask says, temporaries that no glob for results matches
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_umask_mode(tmp_path, umask, mode):
    import meshio

    from jaxmorph.io import write_meshio

    old = os.umask(umask)
    try:
        files = [atomic_write_json(tmp_path / "result.json", {"a": 1}), atomic_write_text(tmp_path / "s.csv", "a\n"),
                 write_meshio(tmp_path / "m.vtu", meshio.Mesh(np.zeros((3, 3)), [("triangle", np.array([[0, 1, 2]]))]))]
        with open(tmp_path / "plain.txt", "w") as fh:  # what open() gives, for comparison
            fh.write("x")
    finally:
        os.umask(old)
    for f in files + [tmp_path / "plain.txt"]:
        assert (os.stat(f).st_mode & 0o777) == mode, (f, oct(os.stat(f).st_mode))


def test_temporary_names_never_look_like_results(tmp_path):
    with atomic_path(tmp_path / "result.json") as tmp:
        name = Path(tmp).name
        assert name.startswith(".result.json.") and name.endswith(".tmp") and is_temporary(name)
        assert list(tmp_path.glob("*.json")) == [] and list(tmp_path.rglob("result.json")) == []
        Path(tmp).write_text("{}")
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_stale_temporaries_of_dead_writers_are_removed_by_the_next_write(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    d = tmp_path / "out"
    d.mkdir()
    stale = d / temporary_name("result.json").replace(f"-{os.getpid()}-", f"-{dead.pid}-")
    live_other = d / temporary_name("summary.json").replace(f"-{os.getpid()}-", f"-{os.getppid()}-")
    live_self = d / temporary_name("x.vtu")
    legacy_old, legacy_new = d / ".result.json.ab12cd34.tmp", d / ".result.json.zz12cd34.tmp"
    keep = d / ".result.json.notours"
    for p in (stale, live_other, live_self, legacy_old, legacy_new, keep):
        p.write_text("partial")
    os.utime(legacy_old, (time.time() - 7200, time.time() - 7200))
    atomic_write_json(d / "result.json", {"ok": True})
    left = sorted(p.name for p in d.iterdir())
    assert stale.name not in left and legacy_old.name not in left
    assert {live_other.name, live_self.name, legacy_new.name, keep.name, "result.json"} == set(left)


def test_a_writer_killed_inside_leaves_a_temporary_the_next_run_removes(tmp_path):
    code = ("import os, signal, sys\n"
            "from jaxmorph.io.atomic import atomic_path\n"
            "with atomic_path(sys.argv[1]) as tmp:\n"
            "    open(tmp, 'w').write('{\"half\": ')\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n")
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path / "result.json")], timeout=120)
    assert p.returncode == -9
    (left,) = tmp_path.iterdir()
    assert is_temporary(left.name) and not left.name.endswith(".json")
    atomic_write_json(tmp_path / "result.json", {"ok": True})
    assert [q.name for q in tmp_path.iterdir()] == ["result.json"]


def test_readme_exit_code_table_is_the_cli_table():
    """Each row of the README's "Errors and exit codes" table is what the CLI's one table gives."""
    import re

    from jaxmorph.cli_errors import exit_code
    from jaxmorph.errors import ConvergenceError, MeshError, Terminated
    from jaxmorph.io.store import RunMismatch, StoreBusy

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = readme.split("## Errors and exit codes", 1)[1].split("\n\n", 3)[2]
    codes = {int(m) for m in re.findall(r"^\| (\d+) \|", table, re.M)}
    assert codes == {0, 1, 2, 130, 143}
    assert exit_code(ParameterError("x"), started=False) == 2 and exit_code(MeshError("x"), started=False) == 2
    assert exit_code(ParameterError("x"), started=True) == 1  # an input judged only during the run
    assert exit_code(ConvergenceError("x"), started=True) == 1
    assert exit_code(OSError("x"), started=False) == 2 and exit_code(OSError("x"), started=True) == 1
    assert exit_code(RunMismatch("x"), started=True) == 2 and exit_code(StoreBusy("x"), started=False) == 2
    assert exit_code(KeyboardInterrupt(), started=True) == 130 and exit_code(Terminated(), started=True) == 143
