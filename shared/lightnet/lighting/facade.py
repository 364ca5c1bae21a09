"""The LightOp facade: the one interface every lighting operator, proxy and multiplexer implements."""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import numpy as np

from ..documents import cut, shown
from ..sampling.stream_keys import stream_key
from .bundle import RequestBundle, wire_result

# Bytes per request row of an op's own temporaries (bundle slices, its radiance, masks): the share
# of a memory estimate (network/memory.py) that every op that works per request counts.
REQUEST_BYTES = 600


@dataclass(frozen=True)
class Check:
    """A param's range or choice: ``check(v)`` says what is wrong with ``v`` (or None); ``text``
    states the rule in the operator reference (docs/manifest-format.md is generated from it)."""

    text: str
    test: Callable[[Any], str | None]

    def __call__(self, v: Any) -> str | None:
        return self.test(v)


def _bound(x: float) -> str:
    """A range's end as the reference writes it: 2^k for large powers of two."""
    return f"2^{x.bit_length() - 1}" if isinstance(x, int) and x >= 1 << 16 and not x & (x - 1) else f"{x:g}"


positive = Check("> 0", lambda v: None if v > 0 else f"must be > 0, got {v!r}")


def at_least(lo: float) -> Check:
    """Values from ``lo`` up."""
    return Check(f">= {_bound(lo)}", lambda v: None if v >= lo else f"must be >= {lo}, got {v!r}")


def in_range(lo: float, hi: float) -> Check:
    """Values from ``lo`` to ``hi``, both included."""
    return Check(f"{_bound(lo)}..{_bound(hi)}",
                 lambda v: None if lo <= v <= hi else f"must be >= {lo} and <= {hi}, got {v!r}")


def one_of(options: tuple[str, ...]) -> Check:
    """One of the given strings."""
    return Check(" | ".join(f"`{o}`" for o in options),
                 lambda v: None if v in options else f"must be one of {', '.join(options)}, got {v!r}")


@dataclass(frozen=True)
class Param:
    """One declared parameter of an operator: its type, default, a one-line description and a check."""

    type: type | tuple[type, ...]
    default: Any
    doc: str = ""
    check: Callable[[Any], str | None] | None = None  # a Check, or any callable(value) -> message or None

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is no value of this param (type, not finite, the check), or None; an int
        passes as a float, a bool only as a bool."""
        types = self.type if isinstance(self.type, tuple) else (self.type,)
        if isinstance(v, bool) and bool not in types or not isinstance(v, types + ((int,) if float in types else ())):
            return f"expected {' or '.join(t.__name__ for t in types)}, got {type(v).__name__} {shown(v)}"
        if float in types and not isinstance(v, bool) and (not math.isfinite(v) if isinstance(v, float) else
                                                            isinstance(v, int) and abs(v) > 1e300):
            return f"must be a finite number, got {shown(v)}"
        return None if self.check is None else cut(self.check(v) or "", 200) or None


# A setup's progress, for the person waiting (CLI bar, job events, viewer): ``(stage, done, total)``,
# e.g. ("global photons", 131072, 200000). Ops call it between chunks / rounds, a few times a second
# at most; the caller throttles what it shows. Plain callables: no redis or asyncio at this layer.
SetupProgress = Callable[[str, int, int], None]


@dataclass
class NodeContext:
    """What a node knows about its place in the network: its name, the network's seed and, while
    it is set up, where to report setup progress (``progress(stage, done, total)``, or None)."""

    name: str
    seed: int = 0
    progress: SetupProgress | None = None


class LightOp(ABC):
    """A lighting operator: ``compute(requests) -> radiance``.

    ``compute`` returns an (n, 3) float64 array: for each request, the radiance this operator's
    light sends from the request's position toward its ``wo``. It must be a pure function of the
    requests (randomness keyed by ``sample_id``), so any bundling or placement gives the same image.
    ``setup`` runs once before the first request (photon shooting, cache pre-passes). ``PARAMS``
    declares the op's params; the constructor fills in defaults and runs their checks, so
    ``self.params`` holds every one, valid. ``memory_estimate`` and ``input_rows`` size the op
    before it exists (the builder refuses a network that cannot fit). Adding an op:
    docs/architecture.md, "Adding an op".
    """

    PARAMS: ClassVar[dict[str, Param]] = {}
    INPUTS: ClassVar[tuple[int, int | None]] = (0, 0)  # (min, max) number of inputs
    # The request fields compute reads: a proxy sends only these (a field an op reads but does not
    # declare is None and fails at once). Default: the whole layout, so an op of your own works
    # unchanged. READS_INPUTS: the op passes its requests on to its inputs (combine), so it also
    # reads whatever they read.
    READS: ClassVar[tuple[str, ...]] = RequestBundle.FIELDS
    READS_INPUTS: ClassVar[bool] = False
    # compute is a node boundary: requests enter rounded to the wire layout with only READS, the
    # result leaves rounded to the wire's float32, in every process alike. Facades that forward to
    # another facade (proxies, muxes, network wrappers) set it False: the node they stand for rounds.
    BOUNDARY: ClassVar[bool] = True
    # The precision of the result as it leaves the node (and crosses the wire): float32, 7 digits,
    # far finer than any estimator's noise. An op that only sums rounded inputs may keep float64.
    RESULT: ClassVar[type] = np.float32
    # False: the op draws only diffuse, mirror and dielectric surfaces, so it refuses a scene with a
    # material of the BSDF library's other kinds (docs/materials.md) instead of drawing it wrong.
    LIBRARY_MATERIALS: ClassVar[bool] = True

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        fn = cls.__dict__.get("compute")
        if fn is not None and cls.__dict__.get("BOUNDARY", cls.BOUNDARY) and not getattr(fn, "boundary", False):
            cls.compute = _node_boundary(fn)

    @classmethod
    def reads_for(cls, scene) -> tuple[str, ...]:
        """The request fields this op reads on ``scene`` (None: not known, the most it may read).
        Both sides of a wire know the scene, so an op may read less where a scene lets it (pathtrace
        reads ``wo`` only where a BSDF-library material can end a camera chain)."""
        return cls.READS

    @property
    def reads(self) -> frozenset[str]:
        """The request fields this node needs: READS, plus its inputs' when it passes requests on."""
        out = frozenset(type(self).reads_for(getattr(self, "scene", None)))
        if type(self).READS_INPUTS:
            for op in getattr(self, "inputs", None) or ():
                out |= op.reads
        return out

    def __init__(self, scene, params: dict, inputs: list["LightOp"], ctx: NodeContext):
        self.params, problems = self.resolve_params(params)
        if problems:
            raise ValueError("; ".join(f"{name}: {problem}" for name, problem in problems))
        self.scene = scene
        self.inputs = inputs
        self.ctx = ctx
        self.name = ctx.name
        self.key = stream_key(ctx.seed, ctx.name)
        if not type(self).LIBRARY_MATERIALS and hasattr(getattr(scene, "materials", None), "library_kinds"):
            refused = scene.materials.library_kinds()
            if refused:
                from ..errors import ValidationError
                op = getattr(type(self), "OP_NAME", type(self).__name__)
                raise ValidationError([f"nodes.{self.name}.op: {op} does not draw material {m!r} of kind {k} yet "
                                       "(pathtrace does: docs/materials.md)" for m, k in refused[:5]])

    @classmethod
    def resolve_params(cls, given: dict) -> tuple[dict[str, Any], list[tuple[Any, str]]]:
        """Every declared param, given or (when absent) its default, int made float where the type
        is float; and (name, problem) for each given name that is unknown or whose value fails its
        param's check. None is a value only for a param whose default is None (an optional one)."""
        full = {name: decl.default for name, decl in cls.PARAMS.items()}
        problems = []
        for name, v in given.items():
            decl = cls.PARAMS.get(name) if isinstance(name, str) else None
            err = (f"unknown param for op {getattr(cls, 'OP_NAME', cls.__name__)!r} "
                   f"(known: {', '.join(sorted(cls.PARAMS)) or 'none'})" if decl is None else
                   None if v is None and decl.default is None else decl.problem(v))
            if err:
                problems.append((name, err))
            elif v is not None:
                full[name] = float(v) if decl.type is float else v
        return full, problems

    def __repr__(self) -> str:
        """``<photonmap 'caustics' map='caustic' photons=20000>``: the op, the node and the params
        that differ from their defaults, on one short line."""
        cls = type(self)
        params = getattr(self, "params", None) or {}
        changed = [f"{k}={shown(v, 40)}" for k, v in params.items()
                   if k not in cls.PARAMS or v != cls.PARAMS[k].default]
        inputs = [getattr(i, "name", "?") for i in getattr(self, "inputs", None) or []]
        words = [getattr(cls, "OP_NAME", cls.__name__), repr(getattr(self, "name", "?")), *changed]
        if inputs:
            words.append(f"inputs={','.join(inputs)}")
        return f"<{cut(' '.join(words), 120)}>"

    # Sizing, before any op exists (network/memory.py walks the network with these): class methods
    # of the resolved params (every one present), so an estimate makes no op and runs no setup.

    @classmethod
    def memory_estimate(cls, params: dict[str, Any], scene, rows: int,
                        threads: int) -> list[tuple[str, float, str]] | dict[str, float]:
        """The large arrays a node of this op would hold or build, as (param, bytes, what) triples:
        ``param`` the one that sizes it (named in a refusal), ``what`` a few words for the message.
        ``rows`` is the largest bundle the node is sent, ``threads`` how many may be in flight.
        An upper bound, not a forecast. A ``{param: bytes}`` dict is accepted too (the older
        plugin protocol). Default: nothing worth counting."""
        return []

    @classmethod
    def input_rows(cls, params: dict[str, Any], bundle_rows: int) -> int:
        """Rows per bundle a node of this op sends its inputs at most. Default ``bundle_rows``,
        the renderer's bundle size: an op passes on (or asks about) the requests it is sent; one
        that makes its own bundles (irradiance_gradients' hemisphere batches) says how large."""
        return bundle_rows

    # Setup protocol. An operator whose preparation splits into independent work items (photon
    # chunks) declares them, so a cluster can fan them out over replicas and merge the results:
    #   n = op.setup_tasks(); parts = [op.run_setup_task(i) for i in range(n)]; op.finish_setup(parts)
    # must leave the operator exactly as op.setup() does. Results are dicts of numpy arrays.

    def setup_tasks(self) -> int:
        """Number of independent setup work items (0: nothing to fan out)."""
        return 0

    def run_setup_task(self, index: int) -> dict[str, np.ndarray]:
        """Do work item ``index``; a pure function of the op's params, scene and seed."""
        raise NotImplementedError(f"{type(self).__name__} has no setup tasks")

    def finish_setup(self, results: list[dict[str, np.ndarray]]) -> None:
        """Take the results of every work item, in index order; default: nothing."""

    # Optional, for a cluster (distribution/fanout.py): setup in rounds, and a build done once.
    #   * more_setup(): after finish_setup, True when another round of tasks follows (setup_tasks()
    #     then counts that round's tasks); so a pre-pass whose rounds depend on each other (the
    #     irradiance cache's fill) fans out each round.
    #   * export_state() / import_state(arrays): an op that overrides them has finish_setup build
    #     something costly (a kd-tree); one replica builds it and exports it as arrays, the
    #     others import them instead of finish_setup, and must end exactly as finish_setup leaves it.

    def more_setup(self) -> bool:
        """After ``finish_setup``: whether another round of setup tasks follows (default: no)."""
        return False

    def export_state(self) -> dict[str, np.ndarray] | None:
        """What ``finish_setup`` built, as named arrays for ``import_state`` (default: nothing)."""
        return None

    def import_state(self, arrays: dict[str, np.ndarray]) -> None:
        """Adopt another replica's ``export_state()`` in place of ``finish_setup``."""
        raise NotImplementedError(f"{type(self).__name__} shares no setup state")

    def setup_stage(self) -> str:
        """A few words naming the setup work now under way (the current round's), for progress
        displays: "global photons", "irradiance cache round 2"; default "setup"."""
        return "setup"

    def report_setup(self, stage: str, done: int, total: int) -> None:
        """Tell ``ctx.progress`` (when set) that ``done`` of ``total`` units of ``stage`` are done."""
        cb = getattr(getattr(self, "ctx", None), "progress", None)
        if cb is not None:
            cb(stage, int(done), int(total))

    def setup(self) -> None:
        """Prepare before serving requests: by default runs every setup task here, in order
        (reporting each one done to ``ctx.progress``)."""
        n = self.setup_tasks()
        if n:
            stage, results = self.setup_stage(), []
            self.report_setup(stage, 0, n)
            for i in range(n):
                results.append(self.run_setup_task(i))
                self.report_setup(stage, i + 1, n)
            self.finish_setup(results)

    @abstractmethod
    def compute(self, requests: RequestBundle) -> np.ndarray:
        """Radiance (n, 3) toward each request's wo."""

    compute.boundary = True   # abstract: nothing to wrap

    def close(self) -> None:
        """Release resources; default: nothing."""


def _node_boundary(compute):
    """``compute`` between the node's two roundings (see ``LightOp.BOUNDARY``)."""
    @functools.wraps(compute)
    def at_boundary(self, requests: RequestBundle) -> np.ndarray:
        inner = requests.for_op(self.reads, f"node {getattr(self, 'name', '?')!r} "
                                            f"({getattr(type(self), 'OP_NAME', type(self).__name__)})")
        return wire_result(compute(self, inner), type(self).RESULT)
    at_boundary.boundary = True
    return at_boundary
