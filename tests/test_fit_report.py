"""Fits users can trust: target validation, identifiability by posterior spread, the fit report
and its exit status, shape targets from jaxmorph's own (deformed) outputs."""

import json
from argparse import Namespace

import meshio
import numpy as np
import pytest

import jaxmorph  # noqa: F401
import jaxmorph.inverse.cli
from jaxmorph.inverse.fit import _identifiability
from jaxmorph.inverse.targets import load_target, read_points, read_targets, read_width_ratios
from jaxmorph.cli import main
from jaxmorph.errors import ParameterError
from jaxmorph.io import write_solution
from jaxmorph.mesh import Mesh, box, rectangle, write_mesh

NAMES = ["left:lR", "left:lh", "left:lz"]


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


# -- metric / width CSVs: every problem named before anything is built ---------------------
@pytest.mark.parametrize("reader", [read_targets, load_target])
def test_wrong_metric_header_names_file_and_expected_columns(tmp_path, reader):
    p = _write(tmp_path, "t.csv", "name,val\ntip_deflection,0.1\n")
    with pytest.raises(ParameterError) as e:
        reader(p)
    msg = str(e.value)
    assert str(p) in msg and "metric,value" in msg and "name,val" in msg


def test_empty_target_file(tmp_path):
    p = _write(tmp_path, "t.csv", "")
    for reader in (read_targets, load_target, read_width_ratios, read_points):
        with pytest.raises(ParameterError, match="empty") as e:
            reader(p)
        assert str(p) in str(e.value)


@pytest.mark.parametrize("value, why", [("abc", "not a number"), ("nan", "not finite"),
                                        ("inf", "not finite"), ("-Infinity", "not finite")])
def test_bad_metric_value_names_row_column_and_value(tmp_path, value, why):
    p = _write(tmp_path, "t.csv", f"metric,value,sigma\ntip_deflection,0.1,0.01\nthickness_ratio,{value},0.1\n")
    with pytest.raises(ParameterError, match=why) as e:
        load_target(p)
    msg = str(e.value)
    assert str(p) in msg and "row 2" in msg and "line 3" in msg and "'value'" in msg and repr(value) in msg


@pytest.mark.parametrize("sigma", ["0", "-0.1", "nan", "x"])
def test_bad_sigma_names_row_column_and_value(tmp_path, sigma):
    p = _write(tmp_path, "t.csv", f"metric,value,sigma\ntip_deflection,0.1,{sigma}\n")
    with pytest.raises(ParameterError) as e:
        read_targets(p)
    msg = str(e.value)
    assert str(p) in msg and "row 1" in msg and "'sigma'" in msg and repr(sigma) in msg


def test_good_metric_csv_and_default_sigma(tmp_path):
    p = _write(tmp_path, "t.csv", "Metric,Value,Sigma\n\ntip_deflection,0.25,0.01\nthickness_ratio,0.9,\n")
    kind, t, _ = load_target(p)
    assert kind == "metrics"
    assert [(x.metric, x.value, x.sigma) for x in t] == [("tip_deflection", 0.25, 0.01), ("thickness_ratio", 0.9, 1.0)]


def test_missing_target_file_names_the_path(tmp_path):
    for name in ("nope.csv", "nope.vtu", "nope.xyz"):
        p = tmp_path / name
        with pytest.raises(ParameterError, match="does not exist") as e:
            load_target(p)
        assert str(p) in str(e.value)


def test_width_csv_bad_value_and_missing_column(tmp_path):
    p = _write(tmp_path, "w.csv", "stage,tissue,left_width,right_width\n39,endoderm,7,10\n39,mesoderm,wide,10\n")
    with pytest.raises(ParameterError) as e:
        load_target(p)
    msg = str(e.value)
    assert str(p) in msg and "row 2" in msg and "'left_width'" in msg and "'wide'" in msg
    p = _write(tmp_path, "w2.csv", "stage,tissue,left_width\n39,endoderm,7\n")
    with pytest.raises(ParameterError, match="right_width") as e:
        load_target(p)
    assert str(p) in str(e.value) and "missing" in str(e.value)
    p = _write(tmp_path, "w3.csv", "stage,tissue,left_width,right_width,left_sd,right_sd\n39,endoderm,7,10,0,0\n")
    with pytest.raises(ParameterError, match="sigma would be 0"):
        read_width_ratios(p)


# -- point clouds --------------------------------------------------------------------------
def test_points_csv_with_xyz_header_is_accepted(tmp_path):
    p = _write(tmp_path, "p.csv", "x,y,z\n0,0,0\n1,0.5,0\n1,1,2.5\n0,1,1\n")
    kind, data, _ = load_target(p, dim=3)
    assert kind == "shape" and data.simplices is None
    np.testing.assert_array_equal(data.points, [[0, 0, 0], [1, 0.5, 0], [1, 1, 2.5], [0, 1, 1]])
    np.testing.assert_array_equal(data.weights, np.ones(4))  # a point cloud: equal weights
    np.testing.assert_array_equal(read_points(_write(tmp_path, "q.csv", "0,0,0\n1,2,3\n0,1,0\n1,0,1\n")),
                                  [[0, 0, 0], [1, 2, 3], [0, 1, 0], [1, 0, 1]])


def test_points_with_nan_or_too_few_columns_are_refused(tmp_path):
    p = _write(tmp_path, "p.csv", "x,y,z\n0,0,0\n1,nan,0\n")
    with pytest.raises(ParameterError, match="non-finite") as e:
        load_target(p, dim=3)
    assert str(p) in str(e.value)
    p = _write(tmp_path, "p.xyz", "0 0 0\n1 1 inf\n")
    with pytest.raises(ParameterError, match="non-finite"):
        read_points(p)
    p = _write(tmp_path, "p2.csv", "x,y\n0,0\n1,1\n0,1\n")
    with pytest.raises(ParameterError, match="need at least 3") as e:
        read_points(p, dim=3)
    assert str(p) in str(e.value)
    assert read_points(p, dim=2).shape == (3, 2)
    p = _write(tmp_path, "p3.csv", "x\n0\n1\n")
    with pytest.raises(ParameterError, match="need at least 2"):
        read_points(p, dim=2)
    p = _write(tmp_path, "p4.csv", "x,y,z\n0,0,0\n1,one,0\n")
    with pytest.raises(ParameterError, match="'one' is not a number") as e:
        read_points(p)
    assert "line 3" in str(e.value) and "'y'" in str(e.value)


# -- shape targets from jaxmorph's own VTU outputs ---------------------------------------------
def _boundary_nodes(mesh):
    return np.unique(np.concatenate([np.asarray(f).ravel() for f in mesh.facets.values()]))


@pytest.mark.parametrize("make", [lambda: box(2, 2, 2, cell_type="tet4"), lambda: box(2, 1, 2, cell_type="tet10"),
                                  lambda: rectangle(3, 2, (1.0, 0.5), "tri6")])
def test_vtu_with_displacement_gives_deformed_boundary_nodes(tmp_path, make):
    mesh = make()
    x = np.asarray(mesh.points)
    u = 0.1 * x ** 2 + 0.05  # a made-up displacement field
    path = write_solution(tmp_path / "sol.vtu", mesh, u)
    pts = read_points(path, dim=mesh.dim)
    b = _boundary_nodes(mesh)
    assert len(b) < mesh.n_points  # the mesh has interior nodes, which must not be targets
    assert pts.shape == (len(b), mesh.dim)
    np.testing.assert_allclose(np.sort(pts, axis=0), np.sort((x + u)[b], axis=0), rtol=0, atol=1e-12)


def test_vtu_with_outer_facet_set_uses_only_outer(tmp_path):
    m = box(2, 2, 2, cell_type="tet4")
    # two faces of the box (one alone would be a flat target, refused)
    outer_facets = np.concatenate([m.facets["xmax"], m.facets["ymax"]])
    mesh = Mesh(m.points, m.cells, m.cell_type, {}, {"outer": outer_facets, "inner": m.facets["xmin"]})
    write_mesh(tmp_path / "m.vtu", mesh)
    mm = meshio.read(tmp_path / "m.vtu")
    u = np.zeros((len(mm.points), 3))
    u[:, 2] = 0.3
    mm.point_data["displacement"] = u
    mm.write(tmp_path / "sol.vtu")
    pts = read_points(tmp_path / "sol.vtu", dim=3)
    outer = np.unique(outer_facets)
    assert pts.shape == (len(outer), 3)
    np.testing.assert_allclose(np.sort(pts, axis=0), np.sort(np.asarray(m.points)[outer] + [0, 0, 0.3], axis=0))


def test_volume_mesh_without_displacement_is_refused(tmp_path):
    for path in (write_mesh(tmp_path / "ref.vtu", box(1, 1, 1, cell_type="tet4")),
                 write_mesh(tmp_path / "ref2d.vtu", rectangle(2, 1))):
        with pytest.raises(ParameterError, match="reference configuration") as e:
            load_target(path)
        assert str(path) in str(e.value) and "deformed surface or point cloud" in str(e.value)
    # a triangulated SURFACE in 3D (not a volume) is a valid target as it is: a tetrahedron's faces
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    tri = meshio.Mesh(P, [("triangle", np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]))])
    tri.write(tmp_path / "surf.vtu")
    data = load_target(tmp_path / "surf.vtu", dim=3)[1]
    assert data.points.shape == (4, 3) and data.simplices.shape == (4, 3, 3)


def test_identifiability_weak_and_undetermined_from_diagonal():
    r = _identifiability(np.diag([100.0, 1.0, 1e-14]), NAMES)
    np.testing.assert_allclose(r["std_log_lambda"], [0.01, 1.0, 0.0], rtol=1e-12, atol=1e-15)
    assert r["determined"] == [True, True, False]
    assert r["undetermined_directions"] == [{"left:lR": 0.0, "left:lh": 0.0, "left:lz": 1.0}]
    assert len(r["weak_directions"]) == 1
    w = r["weak_directions"][0]
    assert w["direction"] == {"left:lR": 0.0, "left:lh": 1.0, "left:lz": 0.0}
    assert abs(w["std_log_lambda"] - 1.0) < 1e-12 and abs(w["singular_value"] - 1.0) < 1e-12
    assert r["singular_values"] == [100.0, 1.0, 1e-14] and len(r["directions"]) == 3
    np.testing.assert_allclose(r["covariance_log_lambda"], np.diag([1e-4, 1.0, 0.0]), atol=1e-15)


def test_identifiability_more_parameters_than_data():
    J = np.array([[10.0, 0.0, 0.0], [0.0, 1.0, 1.0]])  # two data, three parameters
    r = _identifiability(J, NAMES)
    assert len(r["singular_values"]) == 2 and len(r["directions"]) == 3
    # lR is seen alone (std 1/10, not weak); lh + lz is seen with s = √2; lh − lz not at all
    np.testing.assert_allclose(r["std_log_lambda"], [0.1, 0.5, 0.5], rtol=1e-12)
    assert r["determined"] == [True, False, False]
    (und,) = r["undetermined_directions"]
    np.testing.assert_allclose(np.abs([und[n] for n in NAMES]), [0, 2 ** -0.5, 2 ** -0.5], atol=1e-12)
    (weak,) = r["weak_directions"]
    np.testing.assert_allclose(weak["std_log_lambda"], 2 ** -0.5, rtol=1e-12)
    np.testing.assert_allclose([weak["direction"][n] for n in NAMES], [0, 2 ** -0.5, 2 ** -0.5], atol=1e-12)


def test_identifiability_reports_a_large_std_as_weak_and_never_drops_all_stds():
    # the user's case: nothing below a singular-value ratio of 1e-6, yet std(log λh) = 3.9
    r = _identifiability(np.diag([50.0, 1 / 3.9]), NAMES[:2])
    assert r["undetermined_directions"] == [] and r["determined"] == [True, True]
    assert [round(w["std_log_lambda"], 12) for w in r["weak_directions"]] == [3.9]
    # one flat direction must not null every parameter's std
    r = _identifiability(np.array([[10.0, 0, 0], [0, 5.0, 0], [0, 0, 1e-20]]), NAMES)
    np.testing.assert_allclose(r["std_log_lambda"][:2], [0.1, 0.2], rtol=1e-12)
    assert r["determined"] == [True, True, False]
    assert len(r["weak_directions"]) == 1  # std 0.2 > 0.1
    assert _identifiability(np.diag([50.0, 1 / 3.9]), NAMES[:2], weak_std=5.0)["weak_directions"] == []
    json.dumps(r)  # the report goes into fit.json
    bad = _identifiability(np.array([[np.nan, 1.0]]), NAMES[:2])
    assert bad["determined"] == [False, False] and bad["note"]


# -- the CLI: arguments and targets checked before the model, the report, the exit status ------
def _fit_args(tmp_path, target, **kw):
    a = dict(target=str(target), params="lower:lR,lh", method="gauss-newton", starts=1, max_steps=40, lr=0.02,
             volume_conserving=False, bounds=None, model="bilayer2d", resolution=None, scenario=None, set=[],
             start=[], out=str(tmp_path / "o"), distance="surface", align="none", sigma=None, mirror="auto",
             subdivision=None, voxel_size=None, field=None, bands="8", smooth=None)
    a.update(kw)
    return Namespace(**a)


@pytest.mark.parametrize("kw, what", [(dict(max_steps=0), "--max-steps"), (dict(starts=0), "--starts"),
                                      (dict(lr=0.0), "--lr"), (dict(lr=-1.0), "--lr"), (dict(lr=float("nan")), "--lr")])
def test_fit_arguments_checked_before_the_model(tmp_path, monkeypatch, kw, what):
    monkeypatch.setattr(jaxmorph.inverse.cli, "_model", lambda *a: pytest.fail("model built before the checks"))
    p = _write(tmp_path, "t.csv", "metric,value\ntip_deflection,0.1\n")
    with pytest.raises(ParameterError, match=what):
        jaxmorph.inverse.cli.cmd_fit(_fit_args(tmp_path, p, **kw))


def test_bad_target_refused_before_the_model_is_built(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(jaxmorph.inverse.cli, "_model", lambda *a: pytest.fail("model built before the target was checked"))
    p = _write(tmp_path, "t.csv", "metric,value,sigma\ntip_deflection,0.1,0\n")
    # the command line is refused: one line naming the file and the problem, exit 2
    assert main(["fit", "--model", "bilayer2d", "--params", "lower:lR,lh", "--target", str(p), "--out",
                 str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxmorph fit: error: ") and "sigma" in err and str(p) in err and err.count("\n") == 1
    with pytest.raises(ParameterError, match="reference configuration"):
        jaxmorph.inverse.cli.cmd_fit(_fit_args(tmp_path, write_mesh(tmp_path / "ref.vtu", rectangle(2, 1))))


@pytest.fixture(scope="module")
def bilayer_targets(tmp_path_factory):
    from jaxmorph.models import bilayer2d

    v = bilayer2d().metrics({"lower:lR": 0.9, "lower:lh": 1.15})
    p = tmp_path_factory.mktemp("targets") / "bilayer.csv"
    p.write_text(f"metric,value,sigma\ntip_deflection,{float(v['tip_deflection'])!r},0.001\n"
                 f"thickness_ratio,{float(v['thickness_ratio'])!r},0.01\n")
    return p


def test_fit_stopped_by_max_steps_says_so_last_and_fails(tmp_path, capsys, bilayer_targets, monkeypatch):
    monkeypatch.setenv("JAXMORPH_CACHE_DIR", str(tmp_path / "cache"))
    rc = main(["fit", "--model", "bilayer2d", "--params", "lower:lR,lh", "--start", "lower:lh=1", "--target",
               str(bilayer_targets), "--out", str(tmp_path / "o"), "--max-steps", "1"])
    assert rc == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert "NOT CONVERGED" in lines[-1] and "max_steps" in lines[-1]
    rep = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert rep["converged"] is False and rep["best"]["stop"] == "max_steps"


def test_converged_fit_reports_values_stds_and_targets(tmp_path, capsys, bilayer_targets, monkeypatch):
    monkeypatch.setenv("JAXMORPH_CACHE_DIR", str(tmp_path / "cache"))
    rc = main(["fit", "--model", "bilayer2d", "--params", "lower:lR,lh", "--start", "lower:lh=1", "--target",
               str(bilayer_targets), "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert rc == 0
    assert lines[-1].startswith("[fit] converged") and "stop: " in lines[-1]
    rep = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert rep["converged"] is True
    got = [rep["parameters"][k]["value"] for k in ("lower:lR", "lower:lh")]
    np.testing.assert_allclose(got, [0.9, 1.15], rtol=1e-6)
    idf = rep["identifiability"]
    assert idf["determined"] == [True, True] and all(0 < s < 0.1 for s in idf["std_log_lambda"])
    stds = [rep["parameters"][k]["std"] for k in ("lower:lR", "lower:lh")]
    # std of the value = value × std of its log (delta method)
    np.testing.assert_allclose(stds, np.multiply(got, idf["std_log_lambda"]), rtol=1e-10)
    # each parameter with its value and std; each target with value, fit, sigma and residual
    for name, lam, std in zip(["lower:lR", "lower:lh"], [0.9, 1.15], stds):
        (row,) = [ln for ln in lines if ln.split()[1:2] == [name]]
        assert abs(float(row.split()[2]) - lam) < 1e-5 and f"{std:.3g}" in row
    (row,) = [ln for ln in lines if ln.split()[1:2] == ["tip_deflection"]]
    assert row.split()[4] == "0.001" and abs(float(row.split()[5])) < 1e-3
    assert any("weak or undetermined directions: none" in ln for ln in lines)


def test_jaxmorph_solution_vtu_gives_its_deformed_outer_surface(tmp_path):
    """What ``jaxmorph stomach3d`` writes (write_solution) flags its facet sets, so as a shape
    target it gives the deformed OUTER surface — not interior, lumen or cut-plane nodes."""
    from jaxmorph.mesh import tube

    mesh = tube(1.0, [0.5], 2.0, 6, 2, 3, theta_range=(0.0, np.pi), cell_type="tet10")
    x = np.asarray(mesh.points)
    u = np.c_[0.1 * x[:, 2], np.zeros(len(x)), 0.05 * x[:, 0]]
    path = write_solution(tmp_path / "fig.vtu", mesh, u)
    pts = read_points(path, dim=3)
    outer = np.unique(np.asarray(mesh.facets["outer"]))
    assert pts.shape == (len(outer), 3) and len(outer) < len(_boundary_nodes(mesh))
    np.testing.assert_allclose(np.sort(pts, axis=0), np.sort((x + u)[outer], axis=0), rtol=0, atol=1e-12)
