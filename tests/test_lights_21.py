"""Spot and directional lights (issue 21, item 4): the scene YAML and Mitsuba XML read them, and
`pathtrace`, `direct` and the photon maps light a small open scene (a floor, a wall, a cube) as
Mitsuba 3 does (scalar_rgb, rendered here in a child process from the same XML file).

Against Mitsuba: the image mean within 1 % per channel of a 1024-spp Mitsuba reference, and the
RMSE at 64 spp at most 1.1x Mitsuba's own at 64 spp with another seed (both against the reference).
`photon-gi` (photon emission from the light) against `pathtrace`: image means within 1 %.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from lightnet.errors import ValidationError
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import Scene, load_scene_file
from lightnet.scene.lights import DIRECTIONAL, SPOT, PointLights

SPP, REF_SPP = 64, 1024

_XML = """<scene version="3.0.0">
  <integrator type="{integrator}">{integrator_params}</integrator>
  <sensor type="perspective">
    <float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 3, 6" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/>
      <rfilter type="box"/></film>
  </sensor>
  <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="0.6, 0.5, 0.4"/></bsdf>
  <bsdf type="{cube_bsdf}" id="cube">{cube_params}</bsdf>
  <shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
    <ref id="grey"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="3"/><translate z="-2"/></transform>
    <ref id="grey"/></shape>
  <shape type="cube"><transform name="to_world"><scale value="0.5"/><translate y="0.5"/></transform>
    <ref id="cube"/></shape>
  {light}
</scene>
"""
LIGHTS = {
    "spot": """<emitter type="spot">
    <transform name="to_world"><lookat origin="1.5, 3, 2" target="0, 0, 0"/></transform>
    <rgb name="intensity" value="20, 18, 15"/>
    <float name="cutoff_angle" value="30"/><float name="beam_width" value="15"/></emitter>""",
    "directional": """<emitter type="directional">
    <vector name="direction" x="-0.4" y="-1" z="-0.5"/><rgb name="irradiance" value="2, 1.8, 1.5"/></emitter>""",
    "constant": """<emitter type="constant"><rgb name="radiance" value="0.5, 0.6, 0.7"/></emitter>""",
}
DELTA = ("directional", "spot")
# Mitsuba 3.9.1's scalar_rgb `constant` is biased where anything occludes the sky: its scene bbox
# is invalid there, so the emitter's bounding sphere has radius 8.9e-5 and its light samples' shadow
# rays stop after 1.8e-4 (measured: floor points beside the wall 2.5 % brighter than the same sky
# as an emissive sphere, which agrees with lightnet to 0.02 %). Its reference is drawn with that
# sphere: radius 100 around the 6-unit scene, facing in, black, radiance L: the same light.
MITSUBA_SKY = """<shape type="sphere"><float name="radius" value="100"/><boolean name="flip_normals" value="true"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="0.5, 0.6, 0.7"/></emitter></shape>"""
DIFFUSE_CUBE = ("diffuse", '<rgb name="reflectance" value="0.3, 0.6, 0.5"/>')
# A BSDF-library material on the cube: pathtrace's library path for delta lights.
PLASTIC_CUBE = ("roughplastic", '<rgb name="diffuse_reflectance" value="0.3, 0.6, 0.5"/>'
                '<float name="alpha" value="0.2"/><string name="distribution" value="ggx"/>')

_RENDER = """
import sys
import numpy as np
import mitsuba as mi
mi.set_variant("scalar_rgb")
scene = mi.load_file(sys.argv[1])
for spp, seed, out in zip(sys.argv[2::3], sys.argv[3::3], sys.argv[4::3]):
    np.save(out, np.asarray(mi.render(scene, spp=int(spp), seed=int(seed)), dtype=np.float64)[..., :3])
"""


def _xml(tmp: Path, light: str, integrator: str = "path", cube=DIFFUSE_CUBE, mitsuba: bool = False) -> Path:
    path = tmp / f"{light}-{integrator}-{cube[0]}{'-mitsuba' if mitsuba else ''}.xml"
    params = '<integer name="max_depth" value="-1"/>' if integrator == "path" else ""
    emitter = MITSUBA_SKY if mitsuba and light == "constant" else LIGHTS[light]
    path.write_text(_XML.format(integrator=integrator, integrator_params=params, light=emitter,
                                cube_bsdf=cube[0], cube_params=cube[1]))
    return path


def _mitsuba(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(reference at REF_SPP, an image at SPP with another seed), from Mitsuba in a child process
    (loaded beside numba in one process it aborted: tests/test_bsdf_scenes.py), of the scene at
    ``path`` (for `constant`: of its twin with MITSUBA_SKY)."""
    pytest.importorskip("mitsuba", reason="mitsuba not installed: pip install mitsuba for these checks")
    if "constant-" in path.name:
        light, integrator, cube = path.stem.split("-")[:3]
        path = _xml(path.parent, light, integrator, PLASTIC_CUBE if cube == "roughplastic" else DIFFUSE_CUBE, True)
    ref, own = path.with_suffix(".ref.npy"), path.with_suffix(".own.npy")
    subprocess.run([sys.executable, "-c", _RENDER, str(path), str(REF_SPP), "1", str(ref), str(SPP), "2", str(own)],
                   check=True, timeout=300)
    return np.load(ref), np.load(own)


def _lightnet(path: Path, network: str, spp: int = SPP) -> np.ndarray:
    scene = Scene(load_scene_file(path))
    net = build_network(load_manifest(network), scene, seed=0)
    net.setup()
    return Renderer(scene, net, RenderSettings(spp=spp, seed=0)).render().image


def _compare(img: np.ndarray, ref: np.ndarray, own: np.ndarray, what: str) -> None:
    rel = img.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)) - 1
    assert np.all(np.abs(rel) < 0.01), f"{what}: per-channel mean error {rel}"
    rmse, bound = np.sqrt(np.mean((img - ref) ** 2)), 1.1 * np.sqrt(np.mean((own - ref) ** 2))
    assert rmse <= bound, f"{what}: RMSE {rmse:.5f} > 1.1x Mitsuba's own {bound:.5f}"


# --- reading -------------------------------------------------------------------------------------

def test_xml_reads_spot_and_directional(tmp_path):
    desc = load_scene_file(_xml(tmp_path, "spot"))
    (spot,) = desc.point_lights
    assert spot.kind == "spot"
    np.testing.assert_allclose(spot.position, [1.5, 3, 2])
    np.testing.assert_allclose(spot.direction, -np.array([1.5, 3, 2]) / np.linalg.norm([1.5, 3, 2]), atol=1e-12)
    assert spot.cutoff_angle == pytest.approx(math.radians(30)) and spot.beam_width == pytest.approx(math.radians(15))
    np.testing.assert_allclose(spot.intensity, [20, 18, 15])
    (sun,) = load_scene_file(_xml(tmp_path, "directional")).point_lights
    assert sun.kind == "directional"
    np.testing.assert_allclose(sun.direction, np.array([-0.4, -1, -0.5]) / np.linalg.norm([-0.4, -1, -0.5]))
    np.testing.assert_allclose(sun.intensity, [2, 1.8, 1.5])


def _yaml_scene(tmp_path, emitters) -> Path:
    doc = {"camera": {"look_at": {"origin": [0, 1, 4], "target": [0, 0, 0], "up": [0, 1, 0]}, "fov": 40,
                      "width": 8, "height": 8},
           "materials": {"m": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}},
           "shapes": [{"type": "rectangle", "material": "m",
                       "to_world": [[2, 0, 0, 0], [0, 0, 2, 0], [0, -2, 0, 0], [0, 0, 0, 1]]}],
           "emitters": emitters}
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_yaml_spot_defaults_are_mitsubas(tmp_path):
    (s,) = load_scene_file(_yaml_scene(tmp_path, [{"type": "spot", "position": [0, 2, 0], "direction": [0, -2, 0],
                                                    "intensity": [1, 1, 1]}])).point_lights
    assert s.cutoff_angle == pytest.approx(math.radians(20)) and s.beam_width == pytest.approx(math.radians(15))
    np.testing.assert_allclose(s.direction, [0, -1, 0])


@pytest.mark.parametrize("emitter,field,words", [
    ({"type": "spot", "position": [0, 2, 0], "direction": [0, 0, 0], "intensity": 1}, "emitters[0].direction", "zero"),
    ({"type": "spot", "position": [0, 2, 0], "direction": [0, -1, 0], "intensity": 1, "cutoff_angle": 95},
     "emitters[0].cutoff_angle", "<= 90"),
    ({"type": "spot", "position": [0, 2, 0], "direction": [0, -1, 0], "intensity": 1, "cutoff_angle": 20,
      "beam_width": 25}, "emitters[0].beam_width", "<= 20"),
    ({"type": "directional", "direction": [0, -1, 0]}, "emitters[0].irradiance", "missing"),
    ({"type": "directional", "direction": [0, -1, 0], "irradiance": 0}, "emitters[0].irradiance", "emit"),
    ({"type": "directional", "direction": [0, -1, 0], "irradiance": 1, "position": [0, 0, 0]}, "emitters[0]", "position"),
    ({"type": "sun", "direction": [0, -1, 0]}, "emitters[0].type", "'spot'"),
])
def test_yaml_bad_lights_name_the_field(tmp_path, emitter, field, words):
    with pytest.raises(ValidationError) as e:
        load_scene_file(_yaml_scene(tmp_path, [emitter]))
    text = str(e.value)
    assert field in text and words in text, text


def test_spot_flux_share_is_the_falloff_integrated():
    """The closed form a spot's photon share uses equals the falloff integrated numerically."""
    c, b = math.radians(30), math.radians(12)
    lights = PointLights(np.zeros((1, 3)), np.ones((1, 3)), np.array([SPOT]), np.array([[0.0, 0.0, 1.0]]),
                         np.array([c]), np.array([b]))
    theta = (np.arange(200000) + 0.5) / 200000 * math.pi
    w = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    numeric = 2 * math.pi * np.sum(lights.falloff(0, w) * np.sin(theta)) * (math.pi / len(theta))
    assert lights.share[0] * 4 * math.pi == pytest.approx(numeric, rel=1e-6)
    h = 0.5 * (b + c)
    f = lights.falloff(0, np.array([[0, 0, 1.0], [math.sin(c), 0, math.cos(c)], [math.sin(h), 0, math.cos(h)]]))
    np.testing.assert_allclose(f, [1.0, 0.0, 0.5], atol=1e-9)
    sun = PointLights(np.zeros((1, 3)), np.ones((1, 3)), np.array([DIRECTIONAL]), np.array([[0.0, 0.0, -1.0]]),
                      np.zeros(1), np.zeros(1), (np.zeros(3), 2.0))
    assert sun.total_power == pytest.approx(math.pi * 4.0)   # E pi R^2 through the disc


# --- images against Mitsuba ----------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("light", sorted(LIGHTS))
@pytest.mark.parametrize("cube", [DIFFUSE_CUBE, PLASTIC_CUBE], ids=["diffuse", "roughplastic"])
def test_pathtrace_matches_mitsuba(tmp_path, light, cube):
    path = _xml(tmp_path, light, cube=cube)
    ref, own = _mitsuba(path)
    _compare(_lightnet(path, "pathtrace"), ref, own, f"pathtrace {light} {cube[0]}")


@pytest.mark.slow
@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_direct_matches_mitsubas_direct(tmp_path, light):
    path = _xml(tmp_path, light, integrator="direct")
    ref, own = _mitsuba(path)
    _compare(_lightnet(path, "direct"), ref, own, f"direct {light}")


@pytest.mark.slow
@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_photon_gi_mean_matches_pathtrace(tmp_path, light):
    """Photons emitted by the spot (its cone, with the falloff), the directional light (the disc
    over the bounding sphere) and the sky (discs over it from every direction) give the image mean
    path tracing gives, in `photon-gi` and in `gi` (whose gather rays that escape add nothing)."""
    path = _xml(tmp_path, light)
    pt, pm = _lightnet(path, "pathtrace", 256), _lightnet(path, "photon-gi", 16)
    rel = pm.mean(axis=(0, 1)) / pt.mean(axis=(0, 1)) - 1
    assert np.all(np.abs(rel) < 0.01), f"photon-gi {light}: per-channel mean error against pathtrace {rel}"
    gi = _lightnet(path, "gi", 16)
    rel = gi.mean(axis=(0, 1)) / pt.mean(axis=(0, 1)) - 1
    assert np.all(np.abs(rel) < 0.01), f"gi {light}: per-channel mean error against pathtrace {rel}"
    # and photons alone carry the indirect light: photon-gi exceeds direct by what pathtrace does
    direct = _lightnet(path, "direct", 16)
    ind_pm, ind_pt = pm.mean() - direct.mean(), pt.mean() - direct.mean()
    assert ind_pt > 0.05 * pt.mean() and abs(ind_pm / ind_pt - 1) < 0.08, (ind_pm, ind_pt)


# --- photon emission -----------------------------------------------------------------------------

def _emit_scene(tmp_path, emitter) -> Scene:
    return Scene(load_scene_file(_yaml_scene(tmp_path, [emitter])))


def test_spot_photons_stay_in_the_cone_and_carry_its_flux(tmp_path):
    from lightnet.lighting.photons.tracing import emit
    scene = _emit_scene(tmp_path, {"type": "spot", "position": [0, 2, 0], "direction": [0, -1, 0],
                                   "intensity": [3, 2, 1], "cutoff_angle": 40, "beam_width": 10})
    n = 200000
    o, d, power = emit(scene, np.uint64(7), np.arange(n, dtype=np.uint64), n)
    np.testing.assert_allclose(o, np.tile([0, 2, 0], (n, 1)))
    assert (d @ np.array([0, -1, 0]) >= math.cos(math.radians(40)) - 1e-12).all()
    flux = np.array([3, 2, 1]) * scene.point_lights.share[0] * 4 * math.pi
    np.testing.assert_allclose(power.sum(axis=0), flux, rtol=0.01)
    # aimed at a sphere inside the cone: the same power reaches it as unaimed photons bring
    centre, radius = np.array([[0.4, 0.5, 0.0]]), np.array([0.3])
    _, da, pa = emit(scene, np.uint64(8), np.arange(n, dtype=np.uint64), n, toward=(centre, radius))
    to_c = centre[0] - o[0]
    hits = np.linalg.norm(np.cross(d, to_c), axis=1) < radius[0]   # ray passes the sphere (it lies ahead)
    np.testing.assert_allclose(pa.sum(axis=0), power[hits].sum(axis=0), rtol=0.03)
    assert (np.linalg.norm(np.cross(da, to_c), axis=1) < radius[0] + 1e-9).all()


def test_directional_photons_enter_from_a_disc_over_the_scene(tmp_path):
    from lightnet.lighting.photons.tracing import emit
    scene = _emit_scene(tmp_path, {"type": "directional", "direction": [0.3, -1, 0.2], "irradiance": [1, 2, 3]})
    pl, n = scene.point_lights, 100000
    o, d, power = emit(scene, np.uint64(7), np.arange(n, dtype=np.uint64), n)
    np.testing.assert_allclose(d, np.tile(pl.direction[0], (n, 1)))
    assert (np.linalg.norm(o - pl.center, axis=1) > pl.radius).all()          # outside the bounding sphere
    along = (o - pl.center) @ pl.direction[0]
    np.testing.assert_allclose(along, -1.01 * pl.radius)                     # on one plane before it
    np.testing.assert_allclose(power.sum(axis=0), np.array([1, 2, 3]) * math.pi * pl.radius ** 2, rtol=1e-9)


# --- the constant environment --------------------------------------------------------------------

def _furnace(tmp_path, albedo=(0.8, 0.5, 0.2), sky=(1.0, 2.0, 0.5)) -> Path:
    doc = {"camera": {"look_at": {"origin": [0, 0, 4], "target": [0, 0, 0], "up": [0, 1, 0]}, "fov": 40,
                      "width": 16, "height": 16},
           "materials": {"m": {"type": "diffuse", "reflectance": list(albedo)}},
           "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
           "emitters": [{"type": "constant", "radiance": list(sky)}]}
    path = tmp_path / "furnace.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("network", ["pathtrace", "direct"])
def test_white_furnace_convex_sphere_under_a_constant_sky(tmp_path, network):
    """A convex diffuse sphere sees only the sky: it leaves a L exactly (irradiance pi L times a / pi),
    with no noise at all (every cosine-weighted ray escapes); the background is L."""
    a, sky = np.array([0.8, 0.5, 0.2]), np.array([1.0, 2.0, 0.5])
    img = _lightnet(_furnace(tmp_path), network, 4)
    np.testing.assert_allclose(img[0, 0], sky, rtol=1e-6)            # a corner: only the sky
    np.testing.assert_allclose(img[8, 8], a * sky, rtol=1e-6)        # the sphere's centre
    inside = np.all(np.abs(img - a * sky) < 1e-6 * sky, axis=2)
    outside = np.all(np.abs(img - sky) < 1e-6 * sky, axis=2)
    assert inside.sum() > 30 and outside.sum() > 100
    # edge pixels blend the two (box filter): never outside their range
    assert np.all(img >= a * sky - 1e-6) and np.all(img <= sky + 1e-6)


@pytest.mark.parametrize("network", ["photon-gi", "gi"])
def test_white_furnace_photon_networks(tmp_path, network):
    """The photon networks on the furnace: direct light is the sky's (a L), and the photons shot from
    the sky add nothing where nothing is indirect (a convex sphere has no indirect light)."""
    a, sky = np.array([0.8, 0.5, 0.2]), np.array([1.0, 2.0, 0.5])
    img = _lightnet(_furnace(tmp_path), network, 4)
    np.testing.assert_allclose(img[8, 8], a * sky, rtol=1e-6)
    np.testing.assert_allclose(img[0, 0], sky, rtol=1e-6)


def test_sky_photons_enter_from_discs_over_the_scene_with_its_flux(tmp_path):
    from lightnet.lighting.photons.tracing import emit
    scene = Scene(load_scene_file(_furnace(tmp_path, sky=(1.0, 2.0, 0.5))))
    pl, n = scene.point_lights, 100000
    o, d, power = emit(scene, np.uint64(3), np.arange(n, dtype=np.uint64), n)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(d.mean(axis=0)).max() < 0.01                                 # uniform over the sphere
    np.testing.assert_allclose(((o - pl.center) * d).sum(axis=1), -1.01 * pl.radius)  # a plane before it
    assert (np.linalg.norm(o - pl.center, axis=1) > pl.radius).all()
    flux = 4 * math.pi ** 2 * pl.radius ** 2 * np.array([1.0, 2.0, 0.5])          # L pi R^2 x 4 pi
    np.testing.assert_allclose(power.sum(axis=0), flux, rtol=1e-9)


def test_constant_is_read_from_yaml_and_xml(tmp_path):
    assert Scene(load_scene_file(_furnace(tmp_path, sky=(1, 2, 3)))).environment.radiance.tolist() == [1, 2, 3]
    scene = Scene(load_scene_file(_xml(tmp_path, "constant")))
    np.testing.assert_allclose(scene.environment.radiance, [0.5, 0.6, 0.7])
    assert scene.point_lights.count == 0 and scene.area_lights.count == 0
    for bad, field in (({"type": "constant"}, "emitters[0].radiance"),
                       ({"type": "constant", "radiance": [0, 0, 0]}, "emitters[0].radiance")):
        with pytest.raises(ValidationError) as e:
            load_scene_file(_yaml_scene(tmp_path, [bad]))
        assert field in str(e.value), str(e.value)
    with pytest.raises(ValidationError) as e:
        load_scene_file(_yaml_scene(tmp_path, [{"type": "constant", "radiance": 1}] * 2))
    assert "emitters[1]" in str(e.value) and "at most one" in str(e.value)


# --- envmap --------------------------------------------------------------------------------------

def _sky_image() -> np.ndarray:
    """A 32 x 16 lat-long sky with gradients, ripples and a small sun 20x brighter."""
    yy, xx = np.mgrid[0:16, 0:32]
    img = np.stack([0.2 + xx / 32, 0.3 + yy / 16, 0.5 + 0.4 * np.sin(xx * 0.7) * np.cos(yy * 0.5)], -1)
    img[3, 5] = [20, 15, 10]
    return img


_ENV_XML = """<scene version="3.0.0">
  <integrator type="{integrator}"/>
  <sensor type="perspective"><float name="fov" value="100"/>
    <transform name="to_world"><lookat origin="0, 0.5, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/><rfilter type="box"/></film>
  </sensor>
  <shape type="sphere"><float name="radius" value="1"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.6, 0.5"/></bsdf></shape>
  <emitter type="envmap"><string name="filename" value="sky.exr"/><float name="scale" value="1.5"/>
    <transform name="to_world"><rotate y="1" angle="30"/><rotate x="1" angle="20"/></transform></emitter>
</scene>"""


def test_envmap_sampling_matches_its_pdf():
    """chi-square of 400k directions drawn by the map against its pdf integrated over 20 x 40 bins
    of the sphere (world frame, the map rotated); pdf(sample) equals the pdf sample returns; the
    pdf integrates to 1."""
    from scipy.stats import chi2
    from lightnet.scene.environment import EnvMap
    c, s = math.cos(0.5), math.sin(0.5)
    m = np.eye(4)
    m[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    env = EnvMap(_sky_image(), m, 1.0)
    rng = np.random.default_rng(1)
    n = 400000
    d, pdf = env.sample(rng.random((n, 4)))
    np.testing.assert_allclose(env.pdf(d), pdf, rtol=1e-6)

    def uniform_dirs(k):
        z = rng.random((k, 2))
        ct = 1 - 2 * z[:, 0]
        st, ph = np.sqrt(1 - ct ** 2), 2 * np.pi * z[:, 1]
        return np.stack([st * np.cos(ph), st * np.sin(ph), ct], 1)

    w = uniform_dirs(4000000)
    assert env.pdf(w).mean() * 4 * math.pi == pytest.approx(1.0, abs=0.005)
    nt, nphi = 20, 40

    def bins(v):
        it = np.minimum(((1 - v[:, 2]) / 2 * nt).astype(int), nt - 1)
        ip = np.minimum(((np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi)) % 1 * nphi).astype(int), nphi - 1)
        return it * nphi + ip

    observed = np.bincount(bins(d), minlength=nt * nphi)
    expected = np.bincount(bins(w), weights=env.pdf(w), minlength=nt * nphi) / len(w) * 4 * math.pi * n
    keep = expected > 5
    stat = ((observed[keep] - expected[keep]) ** 2 / expected[keep]).sum()
    assert chi2.sf(stat, keep.sum() - 1) > 1e-3, (stat, keep.sum())
    # and a sampler drawn from a wrong density fails the same test (the test can fail)
    d_bad, _ = EnvMap(_sky_image()[::-1], m, 1.0).sample(rng.random((n, 4)))
    bad = np.bincount(bins(d_bad), minlength=nt * nphi)
    assert chi2.sf(((bad[keep] - expected[keep]) ** 2 / expected[keep]).sum(), keep.sum() - 1) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("integrator,network", [("path", "pathtrace"), ("direct", "direct")])
def test_envmap_matches_mitsuba(tmp_path, integrator, network):
    """A diffuse sphere under a rotated, scaled lat-long EXR sky: the background tests the lookup
    (orientation, wrap, bilinear filter), the sphere the lighting. (No occluder: Mitsuba's own
    envmap shares its constant's short shadow rays, see MITSUBA_SKY.)"""
    from lightnet.io import write_exr
    write_exr(tmp_path / "sky.exr", _sky_image())
    path = tmp_path / f"env-{integrator}.xml"
    path.write_text(_ENV_XML.format(integrator=integrator))
    ref, own = _mitsuba(path)
    img = _lightnet(path, network)
    _compare(img, ref, own, f"{network} envmap")
    # the top rows see only the sky: per row, its mean within 1 %
    np.testing.assert_allclose(img[:4].mean(axis=1), ref[:4].mean(axis=1), rtol=0.01)


def test_envmap_is_read_from_yaml_with_its_checks(tmp_path):
    from lightnet.io import write_exr
    from lightnet.scene.dependencies import scene_files_used
    write_exr(tmp_path / "sky.exr", _sky_image())
    path = _yaml_scene(tmp_path, [{"type": "envmap", "filename": "sky.exr", "scale": 2.0}])
    desc = load_scene_file(path)
    assert (tmp_path / "sky.exr").resolve() in scene_files_used(desc)   # goes to workers with the scene
    env = Scene(desc).environment
    assert env.kind == "envmap"
    # -z: u = 0 sits half-way between the last column's centre and the first's; theta = 90 degrees
    # half-way between rows 7 and 8 of 16 (rows lie pole to pole): the four pixels' mean, scaled
    want = 2 * _sky_image()[7:9][:, [31, 0]].mean(axis=(0, 1))
    np.testing.assert_allclose(env.eval(np.array([[0.0, 0.0, -1.0]]))[0], want, rtol=1e-6)
    for bad, field in (({"type": "envmap", "filename": "sky.png"}, "emitters[0].filename"),
                       ({"type": "envmap", "filename": "none.exr"}, "emitters[0].filename"),
                       ({"type": "envmap", "filename": "sky.exr", "scale": -1}, "emitters[0].scale")):
        with pytest.raises(ValidationError) as e:
            load_scene_file(_yaml_scene(tmp_path, [bad]))
        assert field in str(e.value), str(e.value)
