"""The ``lightnet`` command line."""

from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time
from pathlib import Path

from . import __version__
from .errors import ApiError, JobFailed, LightnetError, ServerUnreachable


# Exit codes (docs/cli.md): scripts tell a typo from a failed job from a server that is down.
EXIT_OK = 0
EXIT_BAD_INPUT = 2        # a scene, manifest, value or request refused (every LightnetError not below)
EXIT_JOB_FAILED = 3       # a job waited for ended failed or cancelled
EXIT_UNREACHABLE = 4      # the coordinator did not answer, or answered 502/503/504 (it cannot reach its Redis)
EXIT_USAGE = 64           # the command line itself: an unknown option, a missing argument (sysexits EX_USAGE)
EXIT_INTERRUPTED = 130    # Ctrl-C


def _progress_printer(bar):
    """The render's progress callback: tiles with camera rays/s, on the one progress display."""
    rays = [0]

    def show(res, done, total):
        rays[0] += res.camera_rays
        bar.tiles(done, total, f"{rays[0] / max(bar.elapsed(), 1e-9) / 1e6:5.2f}M camera rays/s")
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
    from .progress import Progress
    from .render import numba_startup
    numba_startup.install()   # cached kernels load without numba's registry set-up (render/numba_startup.py)
    bar = None if a.quiet else Progress(sys.stderr)
    if bar is not None:
        # a cold cache compiles for seconds before the first tile: say why once (the ETA starts
        # at the first tile, so it is not thrown off by it)
        numba_startup.on_first_compile = lambda: bar.note("compiling kernels, first run only")
    from .api import load_network, load_scene, parse_defines, render_result, scene_spp, split_defines
    from .io import write_exr, write_png
    from .io.outputs import check_output
    from .render import RenderSettings
    t_imports = time.perf_counter() - t_start

    out = check_output(a.output, also_png=a.png)  # before any work: a bad path must not cost a render
    scene_defs, manifest_defs = split_defines(parse_defines(a.define))
    t0 = time.perf_counter()
    scene = load_scene(a.scene, width=a.width, height=a.height, defines=scene_defs)
    t_scene = time.perf_counter() - t0
    t0 = time.perf_counter()
    manifest = load_network(a.network, manifest_defs)
    t_manifest = time.perf_counter() - t0
    settings = RenderSettings(spp=scene_spp(scene, a.spp), seed=a.seed if a.seed is not None else manifest.seed,
                              threads=a.threads, aovs=a.aovs, tile_size=a.tile_size)
    progress = None if bar is None else _progress_printer(bar)
    # the same call as lightnet.render(): embedded, or on the cluster (whose layers load only then)
    result = render_result(scene, manifest, settings, a.cluster, progress, scene_path=a.scene,
                           note=None if bar is None else bar.note,
                           setup_progress=None if bar is None else bar.setup)
    if not a.cluster:
        result.phases = {"scene parsing": t_scene, **result.phases}
    t0 = time.perf_counter()
    if out.suffix.lower() == ".png":
        write_png(out, result.image, a.exposure)
    else:
        write_exr(out, result.image, result.aovs if a.aovs else None, metadata=exr_metadata(manifest, settings, result))
        if a.png:
            write_png(out.with_suffix(".png"), result.image, a.exposure)
    t_write = time.perf_counter() - t0
    s = result.seconds
    phases = "  ".join(f"{k}: {v:.2f}s" for k, v in result.phases.items())
    print(f"{out}: {scene.camera.width}x{scene.camera.height} {settings.spp} spp in {s:.2f}s  "
          f"{result.samples / s / 1e3:.1f}k samples/s  {result.rays / s / 1e6:.2f}M rays/s  "
          f"{result.requests} requests  [{phases}]", flush=True)
    if a.verbose:
        _print_breakdown(age0, t_imports, t_scene, t_manifest, result.phases, t_write, time.perf_counter() - t_start)
    return 0


def exr_metadata(manifest, settings, result) -> dict:
    """What made the image, in its EXR header (``lightnet:spp``, ``lightnet:network``, ...)."""
    meta = {"version": __version__, "network": manifest.name, "spp": settings.spp, "seed": settings.seed,
            "render_seconds": round(result.seconds, 6), "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    meta.update({f"{k.replace(' ', '_')}_seconds": round(v, 6) for k, v in result.phases.items() if k != "render frame"})
    return meta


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
    p = _Parser(prog="lightnet", description="Render with a network of LightOps.",
                formatter_class=HelpFormatter)
    p.add_argument("--version", action="version", version=f"lightnet {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    sub.add_parser = _with_formatter(sub.add_parser)
    r = sub.add_parser("render", help="render a scene", formatter_class=HelpFormatter)
    r.add_argument("scene", help="scene file (YAML, JSON or Mitsuba XML)")
    r.add_argument("--network", default="direct", help="manifest file, or a preset name (direct, pathtrace, ...)")
    r.add_argument("-o", "--output", default="out.exr", help="output .exr (float RGB) or .png (sRGB)")
    r.add_argument("--spp", type=int, default=None,
                   help="samples per pixel (default: the scene's camera.spp, a Mitsuba sampler's sample_count, else 16)")
    r.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="render threads")
    r.add_argument("--tile-size", type=int, default=32, help="tile edge in pixels")
    r.add_argument("--seed", type=int, default=None, help="overrides the manifest's seed")
    r.add_argument("--width", type=int, default=None, help="image width in pixels (overrides the scene's camera)")
    r.add_argument("--height", type=int, default=None, help="image height in pixels (overrides the scene's camera)")
    r.add_argument("-D", "--define", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene value (camera.fov=45, shapes.0.material=red) or a manifest value "
                        "(nodes.pt.params.max_depth=4, seed=7); the key's first part says which; repeatable")
    r.add_argument("--aovs", action="store_true", help="one EXR layer per network node")
    r.add_argument("--png", action="store_true", help="also write a PNG beside the EXR")
    r.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    r.add_argument("--cluster", default=None, metavar="REDIS_URL", help="render on a cluster (redis://..., or redis+cluster://host:port,... for a Redis Cluster)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    r.add_argument("-v", "--verbose", action="store_true", help="print where the whole process's time went")
    r.set_defaults(func=cmd_render)
    e = sub.add_parser("examples", help="write the example scenes into a folder (then: lightnet render DIR/cornell-box/scene.yaml)")
    e.add_argument("dir", nargs="?", default="lightnet-examples", help="the folder to write them into")
    e.add_argument("--force", action="store_true", help="overwrite files already there")
    e.set_defaults(func=cmd_examples)
    _add_extra_commands(sub)
    try:
        a = p.parse_args(argv)   # inside: `lightnet --help | head -1` may close the pipe on it
        _check_values(a)
        code = a.func(a)
        sys.stdout.flush()   # here, not at the interpreter's exit: a closed pipe is caught below
        return code
    except JobFailed as exc:
        return _fail(exc, EXIT_JOB_FAILED)
    except ServerUnreachable as exc:
        return _fail(exc, EXIT_UNREACHABLE)
    except ApiError as exc:
        # a gateway or a coordinator without its Redis answers, but cannot serve: as unreachable
        return _fail(exc, EXIT_UNREACHABLE if exc.status in (502, 503, 504) else EXIT_BAD_INPUT)
    except LightnetError as exc:
        return _fail(exc, EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except ModuleNotFoundError as exc:
        # an install without the extra a command needs (docs/cli.md: lightnet[cluster], lightnet[api])
        extra = _EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        return _fail(LightnetError(f"this command needs {exc.name}, which lightnet[{extra}] installs: "
                                   f"pip install 'lightnet[{extra}]'"), EXIT_BAD_INPUT)
    except BrokenPipeError:
        # `lightnet jobs | head`: the reader left; end quietly, and keep the interpreter's final
        # flush of stdout from raising again (Python's documented recipe)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    finally:
        if argv is None:
            # Run as the program: the interpreter's shutdown would walk every object numba and the
            # ops made (0.4-0.5 s of a 1-spp render's whole process); frozen objects are skipped.
            gc.freeze()


# the optional dependencies by the extra that installs them (pyproject.toml)
_EXTRAS = {"redis": "cluster", "msgpack": "cluster", "hiredis": "cluster", "httpx": "client",
           "fastapi": "api", "uvicorn": "api", "prometheus_client": "api", "multipart": "api"}


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` shows each option's default (``(default: 16)``), unless it has none to show or it
    is a secret (a token from the environment must not be printed by ``--help``)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("%(default)" not in text and action.default not in (None, False, [], argparse.SUPPRESS)
                and action.option_strings and action.nargs != 0 and action.dest not in ("token", "password")):
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """argparse with the usage exit code (64) instead of 2, which stays the code of bad input."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _with_formatter(add_parser):
    """Every subcommand's parser shows its defaults (``HelpFormatter``), as ``render``'s does."""
    def add(*args, **kw):
        kw.setdefault("formatter_class", HelpFormatter)
        return add_parser(*args, **kw)
    return add


def _check_values(a) -> None:
    """Numbers argparse reads but cannot bound: bad input (exit 2) naming the option."""
    for name, hi in (("spp", 1 << 20), ("threads", 1024), ("tile_size", 4096), ("width", 16384), ("height", 16384)):
        v = getattr(a, name, None)
        if v is not None and not 1 <= v <= hi:
            raise LightnetError(f"--{name.replace('_', '-')} must be >= 1" + (f", got {v}" if v < 1 else f" and <= {hi}, got {v}"))
    exposure = getattr(a, "exposure", None)
    if exposure is not None and not (math.isfinite(exposure) and abs(exposure) <= 64):
        raise LightnetError(f"--exposure must be a finite number of stops from -64 to 64, got {exposure}")
    seed = getattr(a, "seed", None)
    if seed is not None and not 0 <= seed < 1 << 63:
        raise LightnetError(f"--seed must be from 0 to 2^63-1, got {seed}")


def _fail(exc: Exception, code: int) -> int:
    try:
        print(f"lightnet: error: {exc}", file=sys.stderr)
    except BrokenPipeError:
        pass
    return code


EXAMPLES = Path(__file__).resolve().parent / "examples"   # package data: the example scenes


def cmd_examples(a) -> int:
    """Write the packaged example scenes (and manifests) into ``a.dir``; never over a file."""
    files = sorted(p for p in EXAMPLES.rglob("*.yaml") if p.is_file())
    dest = Path(a.dir)
    clash = [str(dest / f.relative_to(EXAMPLES)) for f in files if (dest / f.relative_to(EXAMPLES)).exists()]
    if clash and not a.force:
        raise LightnetError(f"{dest}: would overwrite {', '.join(clash)} (give --force, or another folder)")
    for f in files:
        out = dest / f.relative_to(EXAMPLES)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(f.read_bytes())
        except OSError as exc:
            raise LightnetError(f"{out}: cannot write ({exc.strerror or exc})") from None
        print(out)
    return 0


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
