"""The BSDF library against Mitsuba 3 (scalar_rgb) for a few direction pairs: eval (f cos) and pdf
agree to float32 precision. Skipped where mitsuba is not installed (``pip install mitsuba``: a
test-only dependency). Mitsuba 3 has no phong: it is tested against its definition only."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.bsdf_cases import unit
from lightnet.scene import bsdfs

mi = pytest.importorskip("mitsuba", reason="mitsuba not installed: pip install mitsuba for these checks")
try:
    mi.set_variant("scalar_rgb")
except Exception as exc:  # pragma: no cover - depends on the wheel
    pytest.skip(f"mitsuba's scalar_rgb variant does not load: {exc}", allow_module_level=True)

AU = bsdfs.CONDUCTORS["Au"]
# (Mitsuba dict, lightnet kind, parameter_row kwargs)
PAIRS = [
    ({"type": "roughconductor", "distribution": "ggx", "alpha": 0.25, "material": "Au"},
     "roughconductor", dict(alpha=0.25, eta=AU[0], k=AU[1])),
    ({"type": "roughconductor", "distribution": "beckmann", "alpha": 0.4, "material": "Cu"},
     "roughconductor", dict(alpha=0.4, distribution="beckmann", eta=bsdfs.CONDUCTORS["Cu"][0],
                            k=bsdfs.CONDUCTORS["Cu"][1])),
    ({"type": "roughconductor", "distribution": "ggx", "alpha": 0.3,
      "eta": {"type": "rgb", "value": [0.2, 0.9, 1.1]}, "k": {"type": "rgb", "value": [3.9, 2.4, 2.1]},
      "specular_reflectance": {"type": "rgb", "value": [0.9, 0.8, 0.7]}},
     "roughconductor", dict(alpha=0.3, eta=(0.2, 0.9, 1.1), k=(3.9, 2.4, 2.1), specular_reflectance=(0.9, 0.8, 0.7))),
    ({"type": "roughdielectric", "distribution": "ggx", "alpha": 0.3, "int_ior": 1.5, "ext_ior": 1.0},
     "roughdielectric", dict(alpha=0.3, ior=1.5)),
    ({"type": "roughdielectric", "distribution": "beckmann", "alpha": 0.5, "int_ior": 1.33, "ext_ior": 1.0},
     "roughdielectric", dict(alpha=0.5, ior=1.33, distribution="beckmann")),
    ({"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}, "int_ior": 1.5,
      "ext_ior": 1.0},
     "plastic", dict(reflectance=(0.6, 0.3, 0.2), ior=1.5)),
    ({"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}, "int_ior": 1.6,
      "ext_ior": 1.0, "nonlinear": True},
     "plastic", dict(reflectance=(0.6, 0.3, 0.2), ior=1.6, nonlinear=True)),
    ({"type": "roughplastic", "distribution": "ggx", "alpha": 0.3, "int_ior": 1.5, "ext_ior": 1.0,
      "diffuse_reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}},
     "roughplastic", dict(alpha=0.3, distribution="ggx", ior=1.5, reflectance=(0.6, 0.3, 0.2))),
    ({"type": "roughplastic", "distribution": "beckmann", "alpha": 0.2, "int_ior": 1.5, "ext_ior": 1.0,
      "nonlinear": True, "diffuse_reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}},
     "roughplastic", dict(alpha=0.2, distribution="beckmann", ior=1.5, reflectance=(0.6, 0.3, 0.2), nonlinear=True)),
    ({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}},
     "diffuse", dict(reflectance=(0.6, 0.3, 0.2))),
]

VIEW = [unit(v) for v in ([0.3, 0.1, 0.9], [0.7, -0.2, 0.4], [-0.1, 0.05, 0.99])]
LIGHT = [unit(v) for v in ([-0.2, 0.05, 0.8], [-0.6, 0.3, 0.5], [0.3, 0.4, 0.6], [-0.3, 0.1, -0.9], [0.5, 0.2, -0.6])]


def _mitsuba(bsdf, wi, wo):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(*wo)          # Mitsuba's wi points to the viewer
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    ctx = mi.BSDFContext()
    return np.array(bsdf.eval(ctx, si, mi.Vector3f(*wi)), dtype=float), float(bsdf.pdf(ctx, si, mi.Vector3f(*wi)))


@pytest.mark.parametrize("mdict,kind,kw", PAIRS, ids=[f"{p[1]}-{i}" for i, p in enumerate(PAIRS)])
def test_eval_and_pdf_match_mitsuba(mdict, kind, kw):
    bsdf = mi.load_dict(mdict)
    row, code = bsdfs.parameter_row(kind, **kw), bsdfs.CODES[kind]
    # Mitsuba's Beckmann G1 is Walter's rational fit (within ~0.4 % per factor here); lightnet's is the exact
    # erf form that its visible-normal sampler integrates to.
    rtol = 8e-3 if mdict.get("distribution") == "beckmann" else 2e-4
    if kind == "roughplastic":   # its coating's tables are integrated (as Mitsuba does) by another quadrature
        rtol = max(rtol, 3e-3)
    nonzero = 0
    for wo in VIEW + ([unit([0.2, -0.3, -0.85])] if kind == "roughdielectric" else []):
        for wi in LIGHT:
            want_f, want_pdf = _mitsuba(bsdf, wi, wo)
            got_f = bsdfs.evaluate(code, row, [wi], [wo])[0]
            got_pdf = bsdfs.pdf(code, row, [wi], [wo])[0]
            np.testing.assert_allclose(got_f, want_f, rtol=rtol, atol=1e-6, err_msg=f"eval wi={wi} wo={wo}")
            np.testing.assert_allclose(got_pdf, want_pdf, rtol=rtol, atol=1e-6, err_msg=f"pdf wi={wi} wo={wo}")
            nonzero += want_f.max() > 0
    assert nonzero >= 5


@pytest.mark.parametrize("name", ["Au", "Cu", "Ag", "Al", "Cr"])
def test_named_conductor_table_is_mitsubas(name):
    params = mi.traverse(mi.load_dict({"type": "conductor", "material": name}))
    np.testing.assert_allclose(bsdfs.CONDUCTORS[name][0], np.array(params["eta.value"]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(bsdfs.CONDUCTORS[name][1], np.array(params["k.value"]), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("mdict,kind,kw", [
    ({"type": "conductor", "material": "Au"}, "conductor", dict(eta=AU[0], k=AU[1])),
    ({"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}, "dielectric", dict(ior=1.5)),
    ({"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}}, "plastic",
     dict(reflectance=(0.6, 0.3, 0.2), ior=1.49 / 1.000277)),
], ids=["conductor", "dielectric", "plastic"])
def test_delta_lobes_weights_match_mitsuba(mdict, kind, kw):
    bsdf = mi.load_dict(mdict)
    row, code = bsdfs.parameter_row(kind, **kw), bsdfs.CODES[kind]
    for wo in VIEW:
        for u0 in (0.01, 0.999):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*wo)
            si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
            bs, w = bsdf.sample(mi.BSDFContext(), si, u0, mi.Point2f(0.3, 0.6))
            wi, weight, pdf, delta = bsdfs.sample(code, row, [wo], [[u0, 0.3, 0.6]])
            mi_delta = bool(mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta))
            assert delta[0] == mi_delta
            if not delta[0]:
                # plastic's diffuse lobe: the warps differ (Mitsuba's is concentric), the values not
                mwo = np.array(bs.wo, dtype=float)
                np.testing.assert_allclose(bsdfs.evaluate(code, row, [mwo], [wo])[0] / bsdfs.pdf(code, row, [mwo], [wo])[0],
                                           np.array(w), rtol=2e-4, atol=1e-6)
                np.testing.assert_allclose(bsdfs.pdf(code, row, [mwo], [wo])[0], float(bs.pdf), rtol=2e-4)
                continue
            np.testing.assert_allclose(wi[0], np.array(bs.wo), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(weight[0], np.array(w), rtol=2e-4, atol=1e-6)
            np.testing.assert_allclose(pdf[0], float(bs.pdf), rtol=2e-4, atol=1e-6)
