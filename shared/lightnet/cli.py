"""The ``lightnet`` command line."""

from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time
from pathlib import Path

from .errors import LightnetError


def _progress_printer(stream):
    t0 = time.perf_counter()
    last = [0.0]
    rays = [0]

    def show(res, done, total):
        el = time.perf_counter() - t0
        rays[0] += res.camera_rays
        if done != total and el - last[0] < 0.25:
            return
        last[0] = el
        eta = el / done * (total - done)
        width = 30
        bar = "#" * (width * done // total) + "-" * (width - width * done // total)
        stream.write(f"\r[{bar}] {done}/{total} tiles  {rays[0] / max(el, 1e-9) / 1e6:5.2f}M camera rays/s  "
                     f"{el:6.1f}s  ETA {eta:6.1f}s ")
        stream.flush()
        if done == total:
            stream.write("\n")
    return show


def _process_age() -> float | None:
    """Seconds since this process started (Linux /proc), or None."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rpartition(")")[2].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def cmd_render(a) -> int:
    if a.cluster:  # first, before any thread starts: a password in the URL must not stay in `ps`
        from .cluster.serve import hide_password_in_argv
        hide_password_in_argv(a.cluster)
    t_start = time.perf_counter()
    age0 = _process_age()
    from .render.numba_startup import install as fast_kernel_loads
    fast_kernel_loads()   # cached kernels load without numba's registry set-up (render/numba_startup.py)
    from .io import write_exr, write_png
    from .io.outputs import check_output
    from .network import build_network, load_manifest
    from .render import Renderer, RenderSettings
    from .scene import load_scene
    t_imports = time.perf_counter() - t_start

    out = check_output(a.output, also_png=a.png)  # before any work: a bad path must not cost a render
    t0 = time.perf_counter()
    scene = load_scene(a.scene)
    t_scene = time.perf_counter() - t0
    t0 = time.perf_counter()
    manifest = load_manifest(a.network)
    t_manifest = time.perf_counter() - t0
    settings = RenderSettings(spp=a.spp, seed=a.seed if a.seed is not None else manifest.seed,
                              threads=a.threads, aovs=a.aovs, tile_size=a.tile_size)
    if a.cluster:
        # The cluster layers load only here: embedded rendering never imports them.
        from .cluster.frames import render_on_cluster
        result = render_on_cluster(a.cluster, scene, manifest, settings, Path(a.scene),
                                   progress=None if a.quiet else _progress_printer(sys.stderr))
    else:
        network = build_network(manifest, scene, memo=a.aovs, seed=settings.seed, threads=a.threads)
        t1 = time.perf_counter()
        network.setup()
        t_light = time.perf_counter() - t1
        renderer = Renderer(scene, network, settings)
        result = renderer.render(progress=None if a.quiet else _progress_printer(sys.stderr))
        result.phases = {"scene parsing": t_scene, "lighting setup": t_light, "render frame": result.seconds}
        network.close()
    t0 = time.perf_counter()
    if out.suffix.lower() == ".png":
        write_png(out, result.image, a.exposure)
    else:
        write_exr(out, result.image, result.aovs if a.aovs else None)
        if a.png:
            write_png(out.with_suffix(".png"), result.image, a.exposure)
    t_write = time.perf_counter() - t0
    s = result.seconds
    phases = "  ".join(f"{k}: {v:.2f}s" for k, v in result.phases.items())
    print(f"{out}: {scene.camera.width}x{scene.camera.height} {a.spp} spp in {s:.2f}s  "
          f"{result.samples / s / 1e3:.1f}k samples/s  {result.rays / s / 1e6:.2f}M rays/s  "
          f"{result.requests} requests  [{phases}]", flush=True)
    if a.verbose:
        _print_breakdown(age0, t_imports, t_scene, t_manifest, result.phases, t_write, time.perf_counter() - t_start)
    return 0


def _print_breakdown(age0, t_imports, t_scene, t_manifest, phases, t_write, t_total) -> None:
    """Where the whole process's time went (``render --verbose``), on stderr."""
    from .render.numba_startup import stats

    rows = [("python start-up and lightnet.cli import", age0),
            ("imports (numpy, numba, Embree, lightnet)", t_imports),
            ("scene parsing", t_scene),
            ("manifest and its ops' modules", t_manifest)]
    rows += [(k, v) for k, v in phases.items() if k != "scene parsing"]
    rows += [("image output", t_write)]
    for name, v in rows:
        if v is not None:
            print(f"  {name:42s} {v:7.3f} s", file=sys.stderr)
    print(f"  {'  of which: kernels loaded from the cache':42s} {stats['seconds']:7.3f} s  "
          f"({stats['kernels']} kernels)", file=sys.stderr)
    whole = (age0 or 0.0) + t_total
    print(f"  {'whole process':42s} {whole:7.3f} s", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lightnet", description="Render with a network of LightOps.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render a scene")
    r.add_argument("scene", help="scene file (YAML, JSON or Mitsuba XML)")
    r.add_argument("--network", default="direct", help="manifest file, or a preset name (direct, pathtrace, ...)")
    r.add_argument("-o", "--output", default="out.exr", help="output .exr (float RGB) or .png (sRGB)")
    r.add_argument("--spp", type=int, default=16, help="samples per pixel")
    r.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    r.add_argument("--tile-size", type=int, default=32)
    r.add_argument("--seed", type=int, default=None, help="overrides the manifest's seed")
    r.add_argument("--aovs", action="store_true", help="one EXR layer per network node")
    r.add_argument("--png", action="store_true", help="also write a PNG beside the EXR")
    r.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    r.add_argument("--cluster", default=None, metavar="REDIS_URL", help="render on a cluster (redis://...)")
    r.add_argument("-q", "--quiet", action="store_true")
    r.add_argument("-v", "--verbose", action="store_true", help="print where the whole process's time went")
    r.set_defaults(func=cmd_render)
    _add_extra_commands(sub)
    a = p.parse_args(argv)
    for name, hi in (("spp", 1 << 20), ("threads", 1024), ("tile_size", 4096)):
        v = getattr(a, name, None)
        if v is not None and not 1 <= v <= hi:
            p.error(f"--{name.replace('_', '-')} must be >= 1" + (f", got {v}" if v < 1 else f" and <= {hi}, got {v}"))
    exposure = getattr(a, "exposure", None)
    if exposure is not None and not (math.isfinite(exposure) and abs(exposure) <= 64):
        p.error(f"--exposure must be a finite number of stops from -64 to 64, got {exposure}")
    seed = getattr(a, "seed", None)
    if seed is not None and not 0 <= seed < 1 << 63:
        p.error(f"--seed must be from 0 to 2^63-1, got {seed}")
    try:
        return a.func(a)
    except LightnetError as exc:
        print(f"lightnet: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        if argv is None:
            # Run as the program: the interpreter's shutdown would walk every object numba and the
            # ops made (0.4-0.5 s of a 1-spp render's whole process); frozen objects are skipped.
            gc.freeze()


def _add_extra_commands(sub) -> None:
    """Commands of higher layers (serve, coordinator), registered only if those layers are installed."""
    from .client_cli import add_commands as add_client_commands
    add_client_commands(sub)  # submit, jobs, cancel: HTTP clients, httpx loads only when they run
    from .convert import add_commands as add_convert_commands
    add_convert_commands(sub)  # convert: Mitsuba XML to a lightnet scene file
    try:
        from .cluster.serve import add_commands
    except ImportError:
        return
    add_commands(sub)


if __name__ == "__main__":
    sys.exit(main())
