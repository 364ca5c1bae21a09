"""Reconstruction filters (render/filters.py): the sampled camera offsets follow the filter, the box
keeps today's offsets bit for bit, and a sharp edge rendered through tent and gaussian filters
matches Mitsuba 3 (scalar_rgb) rendering the same XML file.

The edge scene: an emitting rectangle (radiance 1) covering one side of the view, nothing on the
other, so each column's mean over the rows is the filter's integral across the edge. Mitsuba
renders in a child process (as tests/test_bsdf_scenes.py: beside numba in one process it aborted).
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, stats

from lightnet.errors import ValidationError
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.render.filters import PixelFilter, filter_eval
from lightnet.scene import load_scene
from lightnet.scene.description import FilterDesc, load_scene_file
from lightnet.scene.mitsuba_xml import read_mitsuba
from lightnet.sampling.stream_keys import stream_key

FILTERS = {"tent": FilterDesc("tent", 1.0), "tent-wide": FilterDesc("tent", 1.7),
           "gaussian": FilterDesc("gaussian", 2.0, 0.5), "gaussian-narrow": FilterDesc("gaussian", 1.2, 0.3)}


def _cdf(desc: FilterDesc):
    """The filter's CDF by adaptive quadrature of its definition (independent of the table)."""
    total = integrate.quad(lambda x: filter_eval(desc.type, x, desc.radius, desc.stddev), -desc.radius,
                           desc.radius, points=[0.0])[0]

    def cdf(x):
        x = np.atleast_1d(x)
        return np.array([integrate.quad(lambda t: filter_eval(desc.type, t, desc.radius, desc.stddev),
                                        -desc.radius, min(max(v, -desc.radius), desc.radius),
                                        points=[0.0] if v > 0 else None)[0] for v in x]) / total
    return cdf


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_sampled_offsets_follow_the_filter(name):
    desc = FILTERS[name]
    f = PixelFilter.from_desc(desc)
    u = np.random.default_rng(7).random(20000)
    x = f.sample(u)
    assert np.abs(x).max() <= desc.radius
    cdf = _cdf(desc)
    res = stats.kstest(x, lambda v: cdf(v))
    assert res.pvalue > 1e-3, res
    # Chi-square over 20 equal-probability bins of the exact CDF.
    edges = np.interp(np.linspace(0, 1, 21), cdf(np.linspace(-desc.radius, desc.radius, 2001)),
                      np.linspace(-desc.radius, desc.radius, 2001))
    counts = np.histogram(x, np.r_[-np.inf, edges[1:-1], np.inf])[0]
    chi2 = stats.chisquare(counts)
    assert chi2.pvalue > 1e-3, chi2
    # The check can fail: a tent's samples are not a gaussian's.
    if desc.type == "tent":
        other = FilterDesc("gaussian", 4 * 0.25 * desc.radius, 0.25 * desc.radius)
        assert stats.kstest(x, lambda v: _cdf(other)(v)).pvalue < 1e-6


def test_box_offsets_are_the_stratified_ones_unchanged():
    f = PixelFilter.from_desc(None)
    u = np.random.default_rng(1).random(1000)
    np.testing.assert_array_equal(f.sample(u) + 0.5, u)  # filter_offset returns u itself
    assert PixelFilter.from_desc(FilterDesc()).kind == f.kind


def test_camera_rays_carry_the_filter(tmp_path):
    """End to end through the camera kernel: film positions recovered from the ray directions are
    pixel centre + an offset distributed as the gaussian, independently in x and y."""
    from lightnet.render.camera_kernels import camera_rays
    from helpers.scene_docs import CORNELL, scene_file

    sc = load_scene(scene_file(tmp_path, 8, "cb.yaml", src=CORNELL))
    cam = sc.camera
    desc = FILTERS["gaussian"]
    f = PixelFilter.from_desc(desc)
    spp, w, h = 64, 4, 4
    m = w * h * spp
    o, d, sid = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, np.uint64)
    rot = np.ascontiguousarray(cam.to_world[:3, :3])
    camera_rays(stream_key(3, "renderer"), 2, 2, w, h, cam.width, cam.height, spp, 0, spp, 8, 8, False,
                cam.tan_x, cam.tan_y, rot, cam.origin, o, d, sid, f.kind, f.radius, f.values, f.cumulative)
    local = d @ rot  # rows: the direction in camera space (rot is orthonormal)
    lx, ly = local[:, 0] / local[:, 2], local[:, 1] / local[:, 2]
    px = (1 - lx / cam.tan_x) * cam.width / 2
    py = (1 - ly / cam.tan_y) * cam.height / 2
    ys, xs = np.mgrid[2:2 + h, 2:2 + w]
    ox = px - np.repeat(xs.ravel(), spp) - 0.5
    oy = py - np.repeat(ys.ravel(), spp) - 0.5
    cdf = _cdf(desc)
    for off in (ox, oy):
        assert stats.kstest(off, lambda v: cdf(v)).pvalue > 1e-3
    assert abs(np.corrcoef(ox, oy)[0, 1]) < 0.1


def test_unknown_filters_are_errors_naming_them(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("camera: {fov: 40, width: 4, height: 4, look_at: {origin: [0, 0, 5], target: [0, 0, 0]}, "
                 "filter: {type: lanczos}}\nshapes: [{type: rectangle, emitter: {radiance: [1, 1, 1]}}]\n")
    with pytest.raises(ValidationError, match=r"camera\.filter\.type"):
        load_scene_file(p)
    p.write_text("camera: {fov: 40, width: 4, height: 4, look_at: {origin: [0, 0, 5], target: [0, 0, 0]}, "
                 "filter: {type: tent, stddev: 1}}\nshapes: [{type: rectangle, emitter: {radiance: [1, 1, 1]}}]\n")
    with pytest.raises(ValidationError, match=r"stddev"):
        load_scene_file(p)
    x = tmp_path / "s.xml"
    x.write_text(_edge_xml('<rfilter type="lanczos"/>'))
    with pytest.raises(ValidationError, match=r'rfilter type="lanczos"> is not supported'):
        read_mitsuba(x)


# --- a sharp edge against Mitsuba 3 ----------------------------------------------------------

W, H, SPP = 32, 8, 1024


def _edge_xml(rfilter: str) -> str:
    # The rectangle spans x in [0.37, 20.37] at z = 0: its edge crosses the view off the pixel grid.
    return f"""<?xml version="1.0"?>
<scene version="3.0.0">
  <integrator type="direct"/>
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="{SPP}"/></sampler>
    <film type="hdrfilm"><integer name="width" value="{W}"/><integer name="height" value="{H}"/>
      {rfilter}</film>
  </sensor>
  <shape type="rectangle">
    <transform name="to_world"><scale value="10"/><translate x="10.37"/></transform>
    <emitter type="area"><rgb name="radiance" value="1"/></emitter>
  </shape>
</scene>
"""


_MITSUBA = """
import sys
import numpy as np
import mitsuba as mi
mi.set_variant("scalar_rgb")
scene = mi.load_file(sys.argv[1])
np.save(sys.argv[2], np.asarray(mi.render(scene, seed=5), dtype=np.float64)[..., :3])
"""


def _profiles(tmp_path: Path, rfilter: str) -> tuple[np.ndarray, np.ndarray]:
    """(Mitsuba's, lightnet's) mean over rows of each column's red channel."""
    pytest.importorskip("mitsuba", reason="mitsuba not installed: pip install mitsuba for this check")
    src = tmp_path / f"edge{abs(hash(rfilter))}.xml"
    src.write_text(_edge_xml(rfilter))
    out = src.with_suffix(".npy")
    subprocess.run([sys.executable, "-c", _MITSUBA, str(src), str(out)], check=True, timeout=300)
    theirs = np.load(out)[..., 0].mean(axis=0)
    sc = load_scene(src)
    assert sc.desc.camera.spp == SPP
    net = build_network(load_manifest("direct"), sc, seed=0)
    net.setup()
    ours = Renderer(sc, net, RenderSettings(spp=SPP, seed=0, threads=2)).render().image[..., 0].mean(axis=0)
    net.close()
    return theirs, ours


# Mitsuba's independent sampler gives each column H * SPP = 8192 samples of a 0/1 value, so its
# column mean has a standard error of at most 0.5 / sqrt(8192) = 0.0055; lightnet's stratified one
# far less. 0.025 is 4.5 of those; the box against Mitsuba's gaussian is off by 0.07 at the edge
# (the edge crosses its pixel at 0.37; asserted below). Columns within the filter's radius of the border are left
# out: there Mitsuba renormalises over the samples inside the film, lightnet does not (docs).
TOL = 0.025
CASES = {"tent": ('<rfilter type="tent"/>', 1.0), "tent-wide": ('<rfilter type="tent"><float name="radius" '
                                                                  'value="2.5"/></rfilter>', 2.5),
         "gaussian": ('<rfilter type="gaussian"/>', 2.0), "default": ("", 2.0)}


@pytest.mark.parametrize("case", sorted(CASES))
def test_edge_profile_matches_mitsuba(tmp_path, case):
    rfilter, radius = CASES[case]
    theirs, ours = _profiles(tmp_path, rfilter)
    inner = slice(math.ceil(radius) + 1, W - math.ceil(radius) - 1)
    assert theirs.max() > 0.9 and theirs.min() < 0.1  # the edge is in view
    print(f"{case}: max |lightnet - mitsuba| over inner columns {np.abs(ours - theirs)[inner].max():.4f}")
    assert np.abs(ours - theirs)[inner].max() < TOL, (ours.round(3), theirs.round(3))
    # The check can fail: the box filter's profile (a render with <rfilter type="box">) is far from it.
    if case == "gaussian":
        sc = load_scene(_write(tmp_path, _edge_xml('<rfilter type="box"/>')))
        net = build_network(load_manifest("direct"), sc, seed=0)
        net.setup()
        box = Renderer(sc, net, RenderSettings(spp=64, seed=0, threads=2)).render().image[..., 0].mean(axis=0)
        net.close()
        assert np.abs(box - theirs)[inner].max() > 2 * TOL


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "box.xml"
    p.write_text(text)
    return p
