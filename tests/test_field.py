"""Growth fields: bands, cells and nodal fields of a growth component, their gradient, the weight
of the smoothness and the recovery of a known field with calibrated standard deviations."""

from __future__ import annotations

import numpy as np
import pytest

import jax.numpy as jnp

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.field import growth_field


@pytest.fixture(scope="module")
def small():
    from jaxmorph.models import stomach3d

    return stomach3d(resolution="level1")


def test_bands_cells_and_nodal_fields_map_to_quadrature_points(small):
    f = growth_field(small, "left:lz", "bands", 4)
    assert f.axis.tolist() == [0.0, 0.0, 1.0]  # the tube's long axis
    cells = np.asarray(small.setup.cells["left"])
    v = np.asarray(f.values(jnp.asarray([1.0, 2.0, 3.0, 4.0])))
    assert v.shape == (len(cells), small.setup.base.wdet.shape[1])
    # each quadrature point's band is its reference z over the group's extent, cut in 4
    from jaxmorph.elements import element_geometry

    z = element_geometry(small.setup.mesh).xq[cells][..., 2]
    zn = small.setup.mesh.points[np.unique(small.setup.mesh.cells[cells]), 2]  # the group's extent
    band = np.clip(np.floor((z - zn.min()) / np.ptp(zn) * 4), 0, 3)
    np.testing.assert_array_equal(v, band + 1.0)
    assert f.D.shape == (3, 4)
    c = growth_field(small, "left:lz", "cells")
    assert c.n == len(cells) and np.all(np.abs(c.D).sum(axis=1) == 2)
    # a nodal field reproduces a linear function of position exactly at the quadrature points
    nd = growth_field(small, "left:lz", "nodal")
    mesh = small.setup.mesh
    nodes = np.unique(mesh.cells[cells][:, :4])
    lin = 1.0 + 0.001 * mesh.points[nodes] @ np.array([1.0, 2.0, 3.0])
    xq = element_geometry(mesh).xq[cells]
    np.testing.assert_allclose(np.asarray(nd.values(jnp.asarray(lin))), 1.0 + 0.001 * xq @ [1.0, 2.0, 3.0],
                               rtol=1e-12)
    with pytest.raises(ParameterError, match="growth component"):
        growth_field(small, "left:E", "bands", 4)
    with pytest.raises(ParameterError, match="--bands"):
        growth_field(small, "left:lz", "bands", 0)


def test_a_per_point_field_reaches_the_growth(small):
    f = growth_field(small, "left:lz", "bands", 4)
    vals = np.asarray(f.values(jnp.asarray([1.1, 1.2, 1.3, 1.4])))
    lam = np.asarray(small.problem({"left:lz": vals}).growth.stretches)
    cells = np.asarray(small.setup.cells["left"])
    np.testing.assert_array_equal(lam[cells, :, 2], vals)
    right = np.asarray(small.setup.cells["right"])
    assert np.all(lam[right, :, 2] == 1.0)
    with pytest.raises(ParameterError, match="shape"):
        small.complete({"left:lz": np.ones((len(cells), 7))})


def test_field_gradient_matches_finite_differences(small):
    from jaxmorph.inverse.field_fit import FieldVector
    from jaxmorph.inverse.targets import Target
    from jaxmorph.inverse.warm import WarmResidual, metric_residual

    f = growth_field(small, "left:lz", "bands", 4)
    fv = FieldVector(None, [f])
    targets = [Target("bending_angle", 0.3, 0.01), Target("endoderm_ratio", 0.9, 0.01),
               Target("volume_ratio", 1.1, 0.01)]
    w = WarmResidual(small, fv, metric_residual(small, targets))
    z = np.log([1.05, 1.12, 1.08, 1.2])
    r, u = w.evaluate(jnp.asarray(z))
    w.accept(jnp.asarray(z), u)
    v, g = w.value_and_grad(jnp.asarray(z), u)  # the adjoint gradient
    J = np.asarray(w.jacobian(jnp.asarray(z), u))  # forward tangents
    np.testing.assert_allclose(np.asarray(g), J.T @ np.asarray(r), rtol=1e-8)
    h = 1e-5
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        fp = 0.5 * np.sum(np.asarray(w.evaluate(jnp.asarray(z + e))[0]) ** 2)
        fm = 0.5 * np.sum(np.asarray(w.evaluate(jnp.asarray(z - e))[0]) ** 2)
        assert abs((fp - fm) / (2 * h) - float(g[j])) <= 1e-5 * np.max(np.abs(np.asarray(g)))


def _bilayer_target(tmp_path, true, sigma, n_points=1500, seed=0):
    """A bilayer strip whose lower layer grows along the strip by 4 bands of ``true`` (lh), its
    outline sampled and perturbed by Gaussian noise of ``sigma``; the CSV's path."""
    from jaxmorph.inverse.shape import sample_surface
    from jaxmorph.mesh.surface import surface_map
    from jaxmorph.models import bilayer2d

    m = bilayer2d()
    f = growth_field(m, "lower:lh", "bands", len(true))
    th = {"lower:lh": f.values(jnp.asarray(true))}
    u, st = m.solve(th)
    assert bool(st.converged)
    ff, ft = m.surface_facets
    P = sample_surface(np.asarray(surface_map(ff, ft, 4).simplices(np.asarray(m.deformed(th, u)))), n_points, seed)
    P = P + np.random.default_rng(seed + 1).normal(scale=sigma, size=P.shape)
    p = tmp_path / "outline.csv"
    np.savetxt(p, P, delimiter=",", header="x,y", comments="")
    return p, f


def test_cli_band_field_recovered_with_calibrated_stds(tmp_path, capsys):
    """`jaxmorph fit --field lower:lh --bands 4 --sigma S`: a known piecewise-constant field, noise
    of S on the target: band values within RMS 0.02 and each within 3 of its reported standard
    deviations (at most one outside); fit.json / field.csv / field.vtu laid out as documented."""
    import json

    import meshio

    from jaxmorph.cli import main

    true = np.array([1.05, 1.18, 1.10, 1.25])
    sigma = 0.002
    target, f = _bilayer_target(tmp_path, true, sigma)
    out = tmp_path / "fit"
    rc = main(["fit", "--model", "bilayer2d", "--target", str(target), "--field", "lower:lh", "--bands", "4",
               "--sigma", str(sigma), "--start", "lower:lh=1.0", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text[-2000:]
    rep = json.loads((out / "fit.json").read_text())
    fld = rep["fields"]["lower:lh"]
    assert fld["kind"] == "bands" and fld["axis"] == [1.0, 0.0] and len(fld["bands"]) == 4
    assert rep["alpha_chosen_by"].startswith("evidence") and rep["converged"]
    v = np.array([b["value"] for b in fld["bands"]])
    sd = np.array([b["std"] for b in fld["bands"]])
    assert np.sqrt(np.mean((v - true) ** 2)) < 0.02
    assert np.sum(np.abs(v - true) > 3 * sd) <= 1, (v - true) / sd
    edges = [fld["bands"][0]["z_min"]] + [b["z_max"] for b in fld["bands"]]
    assert np.all(np.diff(edges) > 0) and abs(edges[0]) < 1e-12 and abs(edges[-1] - 1.0) < 1e-12
    # chi2 near the number of data: the noise is what the fit leaves
    assert abs(rep["chi2"] - rep["n_data"]) < 4 * np.sqrt(2 * rep["n_data"])
    rows = (out / "field.csv").read_text().splitlines()
    assert rows[0] == "field,x,y,z,cell,region,value,std" and len(rows) == 1 + len(f.cells)
    assert {r.split(",")[5] for r in rows[1:]} == {"lower"}
    vtu = meshio.read(out / "field.vtu")
    cd = vtu.cell_data["lower_lh"][0]
    assert np.isnan(cd).sum() == vtu.cells[0].data.shape[0] - len(f.cells)
    assert "band 3" in text and "informed by the data" in text


def test_evidence_weight_follows_the_field_roughness(tmp_path):
    """The weight chosen by the evidence is large for a uniform field (smoothness is true) and
    small for a rough one, so a rough field is not smoothed away."""
    from jaxmorph.inverse.field_fit import fit_field
    from jaxmorph.inverse.shape import shape_data
    from jaxmorph.models import bilayer2d

    m = bilayer2d()
    got = {}
    for what, true in (("uniform", [1.12] * 4), ("rough", [1.05, 1.2, 1.05, 1.2])):
        p, f = _bilayer_target(tmp_path, np.array(true), 0.002, n_points=800, seed=3)
        data = shape_data(np.loadtxt(p, delimiter=",", skiprows=1))
        rep = fit_field(m, data, [f], start={"lower:lh": 1.0}, shape=dict(sigma=0.002), progress=None)
        got[what] = rep["alpha"]
        v = np.asarray(rep["fields"]["lower:lh"]["values"])
        assert np.sqrt(np.mean((v - true) ** 2)) < 0.02, (what, v)
    assert got["uniform"] > 10 * got["rough"], got
