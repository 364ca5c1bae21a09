"""Start-up of ``lightnet render`` (issue 13, item 7): cached kernels load without numba's registry
set-up and give the same image; a kernel that is not cached still compiles; ``--verbose`` prints
where the process's time went. (No timing is asserted: bench/startup.py prints the figures.)"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np

from helpers.scene_docs import REPO, scene_file

RENDER = textwrap.dedent("""
    import sys
    import numpy as np
    if sys.argv[1] == "fast":
        from lightnet.render.numba_startup import install, stats
        assert install()
    from lightnet.network import build_network, load_manifest
    from lightnet.render import Renderer, RenderSettings
    from lightnet.scene import load_scene
    sc = load_scene(sys.argv[2])
    images = []
    for name in ("direct", "pathtrace"):
        net = build_network(load_manifest(name), sc)
        net.setup()
        images.append(Renderer(sc, net, RenderSettings(spp=2, threads=2)).render().image)
    np.save(sys.argv[3], np.stack(images))
    if sys.argv[1] == "fast":
        print("kernels", stats["kernels"])
""")


def run_py(code: str, *args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, timeout=600, env=env)


def test_fast_kernel_loads_give_the_same_image(tmp_path):
    scene = scene_file(tmp_path, 24)
    env = dict(os.environ)
    env.pop("LIGHTNET_NUMBA_FULL_REFRESH", None)
    slow = run_py(RENDER, "slow", scene, tmp_path / "slow.npy", env=env)
    fast = run_py(RENDER, "fast", scene, tmp_path / "fast.npy", env=env)
    assert slow.returncode == 0 and fast.returncode == 0, slow.stderr + fast.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "fast.npy"), np.load(tmp_path / "slow.npy"))
    # The kernels really came from the cache through the fast loader (the slow run warmed it).
    assert int(fast.stdout.split()[-1]) >= 3, fast.stdout


def test_a_kernel_not_in_the_cache_still_compiles_after_fast_loads(tmp_path):
    # After fast cache loads numba's registries are not set up; its compiler must set them up
    # itself when something has to be compiled (here a fresh function using numpy and math).
    code = textwrap.dedent("""
        import math, numba, numpy as np
        from lightnet.render.numba_startup import install
        assert install()
        from lightnet.sampling.rng import uniform
        from lightnet.geometry import hit_kernels   # cached kernels
        u = uniform(np.uint64(3), np.arange(10, dtype=np.uint64), 0)
        @numba.njit(cache=False)
        def f(a):
            return np.sort(a)[0] + math.sqrt(a.sum())
        x = np.array([3.0, 1.0, 2.0])
        assert abs(f(x) - (1.0 + math.sqrt(6.0))) < 1e-12
        print("ok")
    """)
    p = run_py(code)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def test_verbose_prints_the_breakdown(tmp_path):
    scene = scene_file(tmp_path, 16)
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene), "--spp", "1", "-q", "-v",
                        "-o", str(tmp_path / "o.exr")], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert p.returncode == 0, p.stderr
    for phase in ("imports (numpy, numba, Embree, lightnet)", "scene parsing", "lighting setup", "render frame",
                  "image output", "kernels loaded from the cache", "whole process"):
        assert phase in p.stderr, (phase, p.stderr)
    whole = float(p.stderr.split("whole process")[1].split()[0])
    assert whole > 0


def test_a_corrupted_cache_file_is_compiled_again_not_a_traceback(tmp_path):
    # A truncated cache file (a full disk, a killed build) must cost a compile, not the render.
    (tmp_path / "kern.py").write_text(textwrap.dedent("""
        import numba
        @numba.njit(cache=True)
        def twice(x):
            return 2.0 * x
    """))
    code = textwrap.dedent("""
        from lightnet.render.numba_startup import install
        assert install()
        import kern
        print(kern.twice(21.0))
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path)}
    env.pop("LIGHTNET_NUMBA_FULL_REFRESH", None)
    first = run_py(code, env=env)
    assert first.returncode == 0 and first.stdout.strip() == "42.0", first.stderr
    cached = [p for p in (tmp_path / "cache").rglob("*") if p.suffix in (".nbc", ".nbi")]
    assert any(p.suffix == ".nbc" for p in cached), cached
    for p in cached:
        if p.suffix == ".nbc":
            p.write_bytes(p.read_bytes()[:7])   # truncated
    again = run_py(code, env=env)
    assert again.returncode == 0 and again.stdout.strip() == "42.0", again.stderr
