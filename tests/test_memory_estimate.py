"""The builder's memory estimate: what it counts, how it names what is too large, and that the
presets stay far below any real machine's memory (bench/memory_estimate.py compares it with peak RSS)."""

from __future__ import annotations

import numpy as np
import pytest

from lightnet.errors import ValidationError
from lightnet.lighting.facade import LightOp, Param
from lightnet.lighting.registry import register
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.network.memory import check_memory, estimate

GIB = 1 << 30


def _photons(cornell_scene, n: int) -> float:
    m = parse_manifest({"output": "g", "nodes": {"g": {"op": "photonmap", "params": {"photons": n}}}})
    return next(i.bytes for i in estimate(m, cornell_scene, threads=1) if i.param == "photons")


def test_presets_fit_a_small_machine(cornell_scene):
    for name in ("direct", "pathtrace", "caustics", "photon-gi", "gi"):
        total = sum(i.bytes for i in estimate(load_manifest(name), cornell_scene, threads=2))
        assert 100 << 20 < total < 2 * GIB, name


def test_photon_part_scales_with_photons(cornell_scene):
    assert _photons(cornell_scene, 2_000_000) == pytest.approx(2 * _photons(cornell_scene, 1_000_000))


def test_refusal_names_node_and_param(cornell_scene, monkeypatch):
    m = parse_manifest({"output": "p", "nodes": {"p": {"op": "pathtrace", "params": {"light_samples": 512}}}})
    with pytest.raises(ValidationError, match=r"nodes\.p\.params\.light_samples: about .* GiB") as e:
        check_memory(m, cornell_scene, threads=4, limit=GIB)
    assert "LIGHTNET_MAX_MEMORY" in str(e.value)
    assert check_memory(m, cornell_scene, threads=4, limit=64 * GIB) > GIB
    # The builder refuses before making any operator.
    monkeypatch.setenv("LIGHTNET_MAX_MEMORY", "1G")
    with pytest.raises(ValidationError, match="light_samples"):
        build_network(m, cornell_scene, threads=4)


@register("test_memory_hog")
class _Hog(LightOp):
    """An op from outside lightnet that declares its own memory."""

    PARAMS = {"cells": Param(int, 1, "cells of 1 KiB")}

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        return {"cells": params["cells"] * 1024}

    def compute(self, requests):
        return np.zeros((len(requests), 3))


def test_operators_may_declare_their_own_estimate(cornell_scene):
    m = parse_manifest({"output": "h", "nodes": {"h": {"op": "test_memory_hog", "params": {"cells": 3 << 20}}}})
    hog = [i for i in estimate(m, cornell_scene) if i.node == "h"]
    assert [(i.param, i.bytes) for i in hog] == [("cells", 3 * GIB)]
    with pytest.raises(ValidationError, match=r"nodes\.h\.params\.cells"):
        check_memory(m, cornell_scene, limit=GIB)


def test_each_builtin_sizes_itself_and_a_subclass_inherits_it(cornell_scene):
    # The estimate is the op's own class method: what estimate() reports for a node is exactly it.
    from lightnet.lighting.direct import Direct

    m = parse_manifest({"output": "d", "nodes": {"d": {"op": "direct", "params": {"samples": 8}}}})
    got = [(i.param, i.bytes, i.what) for i in estimate(m, cornell_scene, threads=2) if i.node == "d"]
    assert got == [("samples", 65536 * 2 * (600 + 128 * 8), "8 shadow rays per request")]
    assert Direct.memory_estimate(m.nodes["d"].params, cornell_scene, 65536, 2) == got

    @register("test_direct_subclass")
    class _Sub(Direct):
        pass

    m = parse_manifest({"output": "d", "nodes": {"d": {"op": "test_direct_subclass", "params": {"samples": 8}}}})
    assert [(i.param, i.bytes, i.what) for i in estimate(m, cornell_scene, threads=2) if i.node == "d"] == got


def test_an_op_that_makes_its_own_bundles_sizes_its_inputs(cornell_scene):
    # irradiance_gradients sends its input batches of batch_rays hemisphere rays, not the renderer's 65536.
    m = parse_manifest({"output": "g", "nodes": {
        "g": {"op": "irradiance_gradients", "inputs": ["d"], "params": {"batch_rays": 1 << 20}},
        "d": {"op": "direct"}}})
    d = next(i for i in estimate(m, cornell_scene, threads=1) if i.node == "d")
    assert d.bytes == (1 << 20) * (600 + 128)


def test_a_sharded_map_counts_one_shard_per_worker_and_the_split(cornell_scene):
    """Placed on the cluster with ``shards: k``, a worker keeps 1/k of the stored map; the split
    holds 16 bytes of every stored photon of the whole map (its float32 position and permutation
    entry) while it runs. Elsewhere ``shards`` changes nothing: the node holds its whole map."""
    from lightnet.lighting.photons.photonmap import PHOTON_STORED_BYTES
    from lightnet.network.memory import SHARD_SPLIT_BYTES

    def parts(shards: int, placement: str = "cluster") -> list[float]:
        m = parse_manifest({"output": "g", "nodes": {"g": {"op": "photonmap", "placement": placement,
                                                             "shards": shards, "params": {"photons": 1_000_000}}}})
        return sorted(i.bytes for i in estimate(m, cornell_scene, threads=1) if i.param == "photons")
    whole, = parts(1)
    for k in (2, 4):
        split, kept = parts(k)
        assert kept == pytest.approx(whole / k)
        assert split == pytest.approx(whole / PHOTON_STORED_BYTES * SHARD_SPLIT_BYTES)
        assert kept + split < whole
    assert parts(4, "local") == [whole]
