"""Property-based tests (hypothesis) of the option parsers, the grid parser, parameter names and the
mesh readers: any input gives a valid value or the project's own error naming it — never another
exception, a non-finite number, or evaluation as code."""

import math
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxmorph  # noqa: F401
from jaxmorph.errors import JaxmorphError, MeshError, ParameterError
from jaxmorph.inverse.sweep import parse_grid
from jaxmorph.io.parse import parse_number
from jaxmorph.model import parse_assignments, parse_names

TEXT = st.text(alphabet=string.printable + "λνé√∞", max_size=40)
NUMBERISH = st.one_of(TEXT, st.floats(allow_nan=True, allow_infinity=True).map(repr),
                      st.integers(-10**30, 10**30).map(str),
                      st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)).map(lambda t: f"{t[0]}/{t[1]}"),
                      st.floats(-10, 1e6).map(lambda v: f"sqrt({v})"))


@settings(max_examples=300, deadline=None)
@given(NUMBERISH)
def test_parse_number_gives_a_finite_float_or_a_parameter_error(text):
    try:
        v = parse_number(text)
    except ParameterError as exc:
        assert str(exc)
        return
    assert isinstance(v, float) and math.isfinite(v)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["lz", "lR", "left:lz", "a", "", "x=y"]), NUMBERISH, NUMBERISH,
                          st.one_of(st.integers(-3, 20).map(str), TEXT)), min_size=0, max_size=3))
def test_parse_grid_gives_finite_points_or_a_parameter_error(axes):
    spec = ",".join(f"{n}={a}:{b}:{k}" for n, a, b, k in axes)
    try:
        names, pts = parse_grid(spec)
    except ParameterError:
        return
    assert pts.shape[1] == len(names) and 1 <= pts.shape[0] <= 1_000_000
    assert np.all(np.isfinite(pts))


@settings(max_examples=300, deadline=None)
@given(TEXT)
def test_names_and_assignments_parse_or_refuse(text):
    try:
        assert parse_names(text)  # a list of names, never empty
    except ParameterError:
        pass
    try:
        vals = parse_assignments(text)
    except ParameterError:
        return
    assert all(math.isfinite(v) for v in vals.values())


def test_no_input_is_evaluated_as_code(tmp_path):
    marker = tmp_path / "x"
    for text in (f'__import__("os").system("touch {marker}")', f"exec('open(\"{marker}\", \"w\")')",
                 "9**9**9", "1e999", "(lambda: 1)()"):
        with pytest.raises(ParameterError):
            parse_number(text)
        with pytest.raises(ParameterError):
            parse_grid(f"lz={text}:1:2")
        with pytest.raises(ParameterError):
            parse_assignments(f"lz={text}")
    assert not marker.exists()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=400), st.sampled_from([".vtu", ".vtk", ".xdmf", ".msh"]))
def test_mesh_readers_refuse_garbage_with_a_mesh_error(tmp_path, data, ext):
    from jaxmorph.mesh import read_mesh

    p = tmp_path / f"g{ext}"
    p.write_bytes(data)
    try:
        read_mesh(p)
    except MeshError as exc:
        assert str(p) in str(exc)
    except JaxmorphError as exc:  # pragma: no cover - any project error is acceptable, but say which
        pytest.fail(f"{type(exc).__name__} instead of MeshError: {exc}")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(['<Xdmf Version="3.0">', "<Domain>", '<Grid Name="m">', "</Grid>", "</Domain>",
                                 "</Xdmf>", '<DataItem Dimensions="4 2" Format="Binary">/etc/passwd</DataItem>',
                                 '<DataItem Dimensions="99999999999 3" Format="XML">1 2 3</DataItem>',
                                 '<Geometry GeometryType="XY">', "</Geometry>", '<Topology TopologyType="Triangle">',
                                 "</Topology>", '<DataItem Format="HDF" Dimensions="2 3">../x.h5:/a</DataItem>']),
                max_size=12))
def test_xdmf_fragments_never_read_outside_or_crash(tmp_path, parts):
    from jaxmorph.mesh import read_mesh

    p = tmp_path / "f.xdmf"
    p.write_text('<?xml version="1.0"?>' + "".join(parts))
    with pytest.raises(MeshError):
        read_mesh(p)
