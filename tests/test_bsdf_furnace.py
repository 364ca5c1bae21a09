"""White-furnace, consistency and reciprocity tests of the BSDF library (lightnet/scene/bsdfs).

Furnace: the mean sample weight is the directional albedo; at albedo 1 it is exactly 1 where the
BSDF conserves energy (Lambertian, perfect mirror, smooth dielectric) and at most 1 elsewhere
(single-scattering microfacets lose energy, plastic's internal-reflection fit is approximate).
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers.bsdf_cases import CASES, row_and_code, unit, viewers
from lightnet.scene import bsdfs
from lightnet.scene.bsdfs import kinds

N = 200_000


def _draw(code, row, wo, n=N, seed=1):
    u = np.random.default_rng(seed).random((n, 3))
    return bsdfs.sample(code, row, np.tile(unit(wo), (n, 1)), u)


def _radiance_scale_removed(weight, wi, wo, eta):
    """Sample weights with the eta_ti^2 of refraction divided out (radiance mode -> energy)."""
    through = wi[:, 2] * wo[2] < 0
    eta_ti = 1.0 / eta if wo[2] > 0 else eta
    return np.where(through[:, None], weight / eta_ti ** 2, weight)


@pytest.mark.parametrize("wo", ["normal", "oblique", "grazing"])
def test_exactly_one_where_energy_is_conserved(wo):
    w = unit(viewers("diffuse")[wo])
    for kind, kw in [("diffuse", dict(reflectance=1.0)), ("conductor", dict()),   # "none": eta 0, k 1
                     ("dielectric", dict(ior=1.5))]:
        row, code = row_and_code(kind, kw)
        wi, weight, pdf, delta = _draw(code, row, w, n=20_000)
        if kind == "dielectric":
            weight = _radiance_scale_removed(weight, wi, w, 1.5)
        np.testing.assert_allclose(weight, 1.0, rtol=1e-12, err_msg=kind)


@pytest.mark.parametrize("case_id,kind,kw", CASES, ids=[c[0] for c in CASES])
def test_energy_at_most_one_at_albedo_one(case_id, kind, kw):
    kw = dict(kw)
    if kind in ("roughconductor", "conductor"):
        kw.update(eta=0.0, k=1.0, specular_reflectance=1.0)     # F = 1
    elif kind == "diffuse":
        kw.update(reflectance=1.0)
    elif kind in ("plastic", "roughplastic"):
        kw.update(reflectance=1.0, specular_reflectance=1.0)
    elif kind == "phong":
        kw.update(reflectance=0.3, specular_reflectance=0.7)    # kd + ks = 1
    row, code = row_and_code(kind, kw)
    for name, wo in viewers(kind).items():
        w = unit(wo)
        wi, weight, pdf, delta = _draw(code, row, w)
        if kind == "roughdielectric":
            weight = _radiance_scale_removed(weight, wi, w, kw["ior"])
        albedo = weight[:, 0].mean()
        err = weight[:, 0].std() / np.sqrt(N)
        # plastic: Mitsuba's fit of the diffuse Fresnel reflectance is good to ~0.1 % at these IORs
        slack = 2e-3 if kind in ("plastic", "roughplastic") else 0.0
        assert albedo <= 1.0 + slack + 4 * err, (case_id, name, albedo)
        # and it is not losing energy wholesale (phong's lobe about the mirror direction dips
        # below the horizon at grazing viewing, where it keeps ks * (part above) only)
        assert albedo > (0.25 if kind == "phong" and name == "grazing" else 0.5), (case_id, name, albedo)
        if kind == "diffuse":
            assert abs(albedo - 1) < 1e-12
        if kind == "roughconductor" and kw["alpha"] <= 0.2 and name == "normal":
            # Nearly smooth: little loss. GGX's long tail puts alpha^2 / (1 + alpha^2) of the
            # normals beyond 45 degrees, whose reflections at normal incidence leave below the horizon.
            floor = 0.99 if kw.get("distribution") == "beckmann" else 1 - 1.5 * kw["alpha"] ** 2
            assert albedo > floor, (case_id, albedo)


@pytest.mark.parametrize("case_id,kind,kw", CASES, ids=[c[0] for c in CASES])
def test_sample_weight_is_eval_over_pdf_and_pdf_matches(case_id, kind, kw):
    row, code = row_and_code(kind, kw)
    for name, wo in viewers(kind).items():
        w = unit(wo)
        wi, weight, pdf, delta = _draw(code, row, w, n=20_000)
        ok = (pdf > 0) & ~delta
        assert ok.sum() > 1000, (case_id, name)
        wos = np.tile(w, (ok.sum(), 1))
        np.testing.assert_allclose(bsdfs.pdf(code, row, wi[ok], wos), pdf[ok], rtol=1e-9, err_msg=name)
        np.testing.assert_allclose(bsdfs.evaluate(code, row, wi[ok], wos) / pdf[ok, None], weight[ok],
                                   rtol=1e-9, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("case_id,kind,kw", CASES, ids=[c[0] for c in CASES])
def test_reciprocity(case_id, kind, kw):
    """f(wi, wo) = f(wo, wi) for reflection; through a dielectric boundary (radiance mode)
    f(wi, wo) / eta(wo)^2 = f(wo, wi) / eta(wi)^2, eta(v) the index on v's side (Veach 1997)."""
    row, code = row_and_code(kind, kw)
    rng = np.random.default_rng(3)
    a, b = unit(rng.normal(size=(5000, 3))), unit(rng.normal(size=(5000, 3)))
    if kind != "roughdielectric":
        a[:, 2], b[:, 2] = np.abs(a[:, 2]), np.abs(b[:, 2])
    fab = bsdfs.evaluate(code, row, a, b) / np.abs(a[:, 2:3])
    fba = bsdfs.evaluate(code, row, b, a) / np.abs(b[:, 2:3])
    if kind == "roughdielectric":
        side = lambda v: np.where(v[:, 2] > 0, 1.0, kw["ior"])[:, None]  # noqa: E731
        fab, fba = fab / side(b) ** 2, fba / side(a) ** 2
    assert np.count_nonzero(fab[:, 0]) > 1000
    np.testing.assert_allclose(fab, fba, rtol=1e-9, atol=1e-12)


def test_twosided_draws_the_back_as_the_front():
    row, code = row_and_code("roughconductor", dict(alpha=0.3))
    two = bsdfs.parameter_row("roughconductor", alpha=0.3, twosided=True)
    wi, wo = unit([[0.2, 0.1, 0.9]]), unit([[-0.3, 0.2, 0.8]])
    back = lambda v: v * np.array([1, 1, -1])  # noqa: E731
    assert bsdfs.evaluate(code, row, back(wi), back(wo))[0, 0] == 0.0      # one-sided: black behind
    np.testing.assert_allclose(bsdfs.evaluate(code, two, back(wi), back(wo)), bsdfs.evaluate(code, row, wi, wo))
    s_wi, s_w, s_pdf, _ = bsdfs.sample(code, two, back(wo), [[0.5, 0.3, 0.7]])
    f_wi, f_w, f_pdf, _ = bsdfs.sample(code, row, wo, [[0.5, 0.3, 0.7]])
    np.testing.assert_allclose(s_wi, back(f_wi))
    np.testing.assert_allclose(s_w, f_w)
    assert s_pdf[0] == f_pdf[0] > 0


def test_named_conductors_match_mitsuba_reflectance_at_normal_incidence():
    """Gold at normal incidence through eval of a nearly smooth roughconductor: F0 = ((n-1)^2+k^2)/((n+1)^2+k^2)."""
    eta, k = np.array(bsdfs.CONDUCTORS["Au"][0]), np.array(bsdfs.CONDUCTORS["Au"][1])
    f0 = ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2)
    row, code = row_and_code("conductor", dict(eta=eta, k=k))
    wi, weight, pdf, delta = bsdfs.sample(code, row, [[0.0, 0.0, 1.0]], [[0.5, 0.5, 0.5]])
    assert delta[0]
    np.testing.assert_allclose(weight[0], f0, rtol=1e-12)
    assert weight[0, 0] > weight[0, 2]            # gold is yellow
    assert bsdfs.conductor_ior("au") == bsdfs.CONDUCTORS["Au"]
    assert bsdfs.conductor_ior("unobtainium") is None
