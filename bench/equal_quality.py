"""Equal-quality benchmark, the headline figure: the time networks/gi.yaml needs to reach a given RMSE
against ../shared/reference/cornell-box/full.exr, beside networks/pathtrace.yaml and (when mitsuba is
installed) Mitsuba 3's path tracer on the same scene, in the same run.

usage: python bench/equal_quality.py [--threads N] [--target RMSE] [--repeat 2] [--profile] [--no-mitsuba]
                                    [--gi MANIFEST]
       python bench/equal_quality.py --whole-process [--gi-spp 64] [--threads N]

--whole-process (issue 22, item 3): gi.yaml at --gi-spp as one `lightnet render` process, then Mitsuba
3 llvm_ad_rgb's path tracer as one process per rung of an spp ladder until its image is at least as
good by both RMSE and 8x8-block p95; both whole-process wall times (interpreter start, imports, JIT,
scene load, setup, render, writing the image) side by side.

The target is the RMSE of Mitsuba's own 64 spp image (llvm_ad_rgb if it loads, else scalar_rgb),
or --target, or the reference README's 0.0229 when Mitsuba is absent. Each lightnet network climbs
a ladder of square spp counts (perfectly stratified pixels) until its image reaches the target; its
time is lighting setup (photon maps, the irradiance cache) plus the render, all on --threads
threads, numba kernels warmed up first. Mitsuba's time is its 64 spp render (JIT warm-up excluded).
Numbers only: nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from lightnet.io import read_exr  # noqa: E402
from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402

REF = REPO.parent / "shared" / "reference" / "cornell-box" / "full.exr"
SCENE = REPO / "examples" / "cornell-box" / "scene.yaml"
README_64SPP = 0.0229  # Mitsuba's 64 spp RMSE against full.exr, from ../shared/reference/README.md
LADDERS = {"gi": [9, 12, 16, 20, 25, 30, 36, 49, 64, 81, 100],
           "pathtrace": [16, 25, 30, 36, 42, 49, 64, 81, 100, 144, 196, 256]}


def rmse(img: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((img - ref) ** 2)))


def block_p95(img: np.ndarray, ref: np.ndarray, block: int = 8) -> float:
    """p95 of the relative error of 8x8-pixel block means (luminance), the block errors blurred
    3x3 first (issue 13): the low-frequency error, blotches, that RMSE mixes with pixel noise."""
    w = np.array([0.2126, 0.7152, 0.0722])
    H, W = (img.shape[0] // block) * block, (img.shape[1] // block) * block

    def means(a):
        return (a[:H, :W] @ w).reshape(H // block, block, W // block, block).mean(axis=(1, 3))

    bt, br = means(img), means(ref)
    rel = bt / np.maximum(br, 1e-6 * max(float(br.max()), 1e-30)) - 1
    pad = np.pad(rel, 1, mode="edge")
    blur = sum(pad[i:i + rel.shape[0], j:j + rel.shape[1]] for i in range(3) for j in range(3)) / 9
    return float(np.quantile(np.abs(blur), 0.95))


MANIFESTS = {"gi": "gi", "pathtrace": "pathtrace"}  # row name -> manifest path or preset (--gi)


def run_network(scene, name: str, spp: int, threads: int):
    """(image, setup seconds, render seconds, network) for one fresh build of row ``name``."""
    net = build_network(load_manifest(MANIFESTS[name]), scene)
    t0 = time.perf_counter()
    net.setup()
    t_setup = time.perf_counter() - t0
    res = Renderer(scene, net, RenderSettings(spp=spp, threads=threads)).render()
    return res.image, t_setup, res.seconds, net


def warm_up(scene, name: str) -> None:
    """Compile numba kernels (cached on disk after the first run) outside the timings."""
    net = build_network(load_manifest(MANIFESTS[name]), scene)
    for op in net.nodes.values():
        # Cut setup work down: warming needs each code path once, not the real amounts.
        p = getattr(op, "params", {})
        if "photons" in p:
            p["photons"] = min(p["photons"], 2000)
    net.setup()
    r = Renderer(scene, net, RenderSettings(spp=1, threads=1))
    r.render(tiles=r.tiles()[:2])


def climb(scene, name: str, target: float, ref: np.ndarray, threads: int, target_p95: float | None = None):
    """Climb the spp ladder until the image reaches ``target`` RMSE and, if given, ``target_p95``
    block error (equal quality means both): (spp, rmse, reached). The image is a pure function of
    (scene, network, spp, seed), so one run per rung settles its errors."""
    for spp in LADDERS[name]:
        img, ts, tr, _ = run_network(scene, name, spp, threads)
        e, b = rmse(img, ref), block_p95(img, ref)
        print(f"  {name:9s} {spp:4d} spp  rmse {e:.5f}  block p95 {b * 100:5.2f} %  "
              f"(setup {ts:5.2f}s render {tr:5.2f}s)", flush=True)
        if e <= target and (target_p95 is None or b <= target_p95):
            return spp, e, True
    return spp, e, False


def mitsuba_variants() -> list[str]:
    try:
        import mitsuba_ref
    except ImportError:
        return []
    return mitsuba_ref.available_variants()


def mitsuba_run(variant: str, ref: np.ndarray, spp: int = 64) -> tuple[float, float, float] | None:
    """(rmse, seconds, block p95) of Mitsuba's path tracer at ``spp`` with ``variant``, None if it fails."""
    import mitsuba_ref
    try:
        img, secs = mitsuba_ref.render(variant, spp)
    except Exception as exc:  # a variant that loads may still fail to render here
        print(f"  mitsuba {variant}: failed ({exc})")
        return None
    return rmse(img, ref), secs, block_p95(img, ref)


def profile_gi(scene, spp: int) -> str:
    """Where gi.yaml's time goes: cProfile of setup and of every tile on one thread."""
    net = build_network(load_manifest(MANIFESTS["gi"]), scene)
    pr = cProfile.Profile()
    pr.enable()
    net.setup()
    r = Renderer(scene, net, RenderSettings(spp=spp, threads=1))
    for tile in r.tiles():
        r.render_tile(tile)
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(14)
    ig = net.nodes.get("indirect")
    head = f"setup seconds per node: { {k: round(v, 2) for k, v in net.setup_seconds.items()} }\n"
    if ig is not None and hasattr(ig, "stats"):
        head += f"irradiance cache: {ig.stats}\n"
    return head + s.getvalue()


MITSUBA_LADDER = [16, 32, 64, 96, 128, 192, 256, 384, 512, 768, 1024]
MITSUBA_PROCESS = """
import sys, numpy as np
sys.path.insert(0, {bench!r})
import mitsuba_ref
img, _ = mitsuba_ref.render({variant!r}, {spp}, warmup=False)
np.save({out!r}, img)
"""


def timed_process(cmd: list[str], env: dict | None = None) -> float:
    """Wall seconds of one whole process, from its start to its exit."""
    import subprocess
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def whole_process(gi_spp: int, threads: int, variant: str = "llvm_ad_rgb") -> None:
    """gi.yaml at ``gi_spp`` against Mitsuba climbing MITSUBA_LADDER, both as whole processes."""
    import tempfile
    import mitsuba_ref
    ref = read_exr(REF)[0]
    env = dict(os.environ)
    if "DRJIT_LIBLLVM_PATH" not in env and os.path.exists(mitsuba_ref.LLVM_DEFAULT):
        env["DRJIT_LIBLLVM_PATH"] = mitsuba_ref.LLVM_DEFAULT
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "gi.exr")
        cmd = [sys.executable, "-m", "lightnet.cli", "render", str(SCENE), "--network", MANIFESTS["gi"],
               "--spp", str(gi_spp), "--threads", str(threads), "-o", out, "-q"]
        timed_process(cmd)  # numba's on-disk cache filled: later runs measure a user's second render
        t_gi = timed_process(cmd)
        img = read_exr(out)[0]
        e_gi, b_gi = rmse(img, ref), block_p95(img, ref)
        print(f"  gi.yaml          {gi_spp:5d} spp  rmse {e_gi:.5f}  block p95 {b_gi * 100:5.2f} %  "
              f"whole process {t_gi:6.2f}s", flush=True)
        for spp in MITSUBA_LADDER:
            npy = os.path.join(tmp, f"m{spp}.npy")
            code = MITSUBA_PROCESS.format(bench=str(HERE), variant=variant, spp=spp, out=npy)
            t_m = timed_process([sys.executable, "-c", code], env)
            m = np.load(npy)
            e_m, b_m = rmse(m, ref), block_p95(m, ref)
            ok = e_m <= e_gi and b_m <= b_gi
            print(f"  mitsuba {variant} {spp:5d} spp  rmse {e_m:.5f}  block p95 {b_m * 100:5.2f} %  "
                  f"whole process {t_m:6.2f}s" + ("  <- equal quality" if ok else ""), flush=True)
            if ok:
                print(f"\nequal quality (rmse <= {e_gi:.5f} and block p95 <= {b_gi * 100:.2f} %): gi.yaml "
                      f"{t_gi:.2f}s at {gi_spp} spp, Mitsuba {variant} {t_m:.2f}s at {spp} spp; "
                      f"gi's time / Mitsuba's = {t_gi / t_m:.2f}")
                return
        print("Mitsuba did not reach gi's quality on its ladder")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--whole-process", action="store_true", help="issue 22 item 3: whole-process times (above)")
    ap.add_argument("--gi-spp", type=int, default=64)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--target", type=float, default=None, help="RMSE to reach (default: Mitsuba's 64 spp RMSE)")
    ap.add_argument("--target-p95", type=float, default=None,
                    help="8x8-block error p95 to reach as well (default: Mitsuba's 64 spp one; none without Mitsuba)")
    ap.add_argument("--repeat", type=int, default=2, help="best of N timings (the machine is shared and noisy)")
    ap.add_argument("--gi", default="gi", help="manifest (or preset name) standing for gi.yaml")
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--profile", action="store_true", help="also profile gi.yaml at the spp it needed")
    a = ap.parse_args()
    MANIFESTS["gi"] = a.gi
    if a.whole_process:
        print(f"Cornell box 256x256 against {REF.name}, {a.threads} threads, whole processes")
        whole_process(a.gi_spp, a.threads)
        return
    ref = read_exr(REF)[0]
    scene = load_scene(SCENE)
    print(f"Cornell box 256x256 against {REF.name}, {a.threads} threads, best of {a.repeat} interleaved timings")
    variants = [] if a.no_mitsuba else mitsuba_variants()
    mit = {}
    for v in variants:
        r = mitsuba_run(v, ref)
        if r is not None:
            mit[v] = r
            print(f"  mitsuba   {v:12s}   64 spp  rmse {r[0]:.5f}  block p95 {r[2] * 100:5.2f} %  ({r[1]:5.2f}s)",
                  flush=True)
    if a.target is not None:
        target, why = a.target, "--target"
    elif mit:
        v = "llvm_ad_rgb" if "llvm_ad_rgb" in mit else next(iter(mit))
        target, why = mit[v][0], f"Mitsuba {v} 64 spp"
    else:
        target, why = README_64SPP, "README's Mitsuba 64 spp"
    target_p95 = a.target_p95
    if target_p95 is None and mit:
        target_p95 = mit["llvm_ad_rgb" if "llvm_ad_rgb" in mit else next(iter(mit))][2]
    print(f"target rmse {target:.5f} ({why})" + (f", block p95 {target_p95 * 100:.2f} %" if target_p95 else ""))
    for name in ("gi", "pathtrace"):
        warm_up(scene, name)
    reached = {name: climb(scene, name, target, ref, a.threads, target_p95) for name in ("gi", "pathtrace")}
    # Timings interleaved round by round, best of --repeat: the machine's load drifts, and
    # measuring each system in its own stretch of time would compare loads, not renderers.
    best: dict[str, tuple[float, float, float]] = {}
    for _ in range(a.repeat):
        for name, (spp, _e, _ok) in reached.items():
            _, ts, tr, _ = run_network(scene, name, spp, a.threads)
            if name not in best or ts + tr < sum(best[name][:2]):
                best[name] = (ts, tr, 0.0)
        for v in mit:
            r = mitsuba_run(v, ref)
            if r is not None and (f"mitsuba {v}" not in best or r[1] < best[f"mitsuba {v}"][1]):
                best[f"mitsuba {v}"] = (0.0, r[1], 0.0)
    print(f"\ntime to reach rmse {target:.5f} (best of {a.repeat}; lightnet: lighting setup + render):")
    t_gi = sum(best["gi"][:2])
    for n, (ts, tr, _) in best.items():
        if n in reached:
            spp, e, ok = reached[n]
            note = f"{spp} spp, rmse {e:.5f}" + ("" if ok else " (target not reached)")
            split = f"setup {ts:5.2f}s + render {tr:5.2f}s"
        else:
            note, split = f"64 spp, rmse {mit[n.split()[1]][0]:.5f}", ""
        ratio = "" if n == "gi" else f"time / gi's = {(ts + tr) / t_gi:5.2f}"
        print(f"  {n:20s} {ts + tr:6.2f}s  {note:28s} {split:32s} {ratio}")
    if a.profile:
        print("\nprofile of gi.yaml (one thread):")
        print(profile_gi(scene, reached["gi"][0]))


if __name__ == "__main__":
    main()
