"""Hostile request bundles against a real two-worker cluster: how each one ends, how fast, and what
it costs the workers.

Every case is written straight into a replica stream of a running pathtrace session (as anyone who
can write to the Redis could). For each: the dead-letter reason, the seconds until it was
dead-lettered, the delivery count (1 = at once, no retry), and, where the bundle names a reply
stream of the session, whether its caller got the error. Then both workers must still be alive,
their memory is compared with before, and a frame is rendered and compared with the embedded one.

    .venv/bin/python bench/hostile_bundles.py
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))

from lightnet.distribution.channel import Channel  # noqa: E402
from lightnet.distribution.codec import Header, encode  # noqa: E402
from lightnet.distribution.keys import SessionKeys  # noqa: E402
from lightnet.distribution.link import connect  # noqa: E402
from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.lighting.bundle import RequestBundle  # noqa: E402
from lightnet.network import build_network, parse_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402

N = 16


def good() -> RequestBundle:
    return RequestBundle(np.tile([0.0, 0.5, 0.5], (N, 1)), np.tile([0, 0, 1.0], (N, 1)), np.tile([0, 0, 1.0], (N, 1)),
                         np.zeros(N, np.int32), np.arange(N, dtype=np.uint64))


def changed(field: str, row: int, value) -> dict:
    a = {k: np.array(v) for k, v in good().arrays().items()}
    a[field][row] = value
    return a


def doc(h: dict, arrays: dict, v=1) -> bytes:
    return msgpack.packb({"v": v, "h": h, "a": arrays, "m": {}}, use_bin_type=True)


def cases(keys, network: str, n_mat: int) -> list[tuple[str, bytes, bool]]:
    """(name, payload, has a trustworthy reply stream)."""
    reply = keys.reply("hostile-bench")
    hdr = dict(kind="request", network=network, node="pt", bundle_id="x", reply_to=reply, attempt=0,
               created_at=0.0, trace_id="")

    def req(arrays, **h):
        return encode(Header(**{**hdr, **h}), arrays)
    ok = good().arrays()
    raw_arr = {k: {"dtype": np.asarray(v).dtype.str, "shape": list(np.shape(v)), "data": np.asarray(v).tobytes()}
               for k, v in ok.items()}
    deep = b"\x91" * 5000 + b"\xc0"
    out = [
        ("garbage bytes", b"\x93 not a bundle at all", False),
        ("empty payload", b"", False),
        ("truncated bundle", req(ok)[:200], False),
        ("msgpack nesting 5000 deep", deep, False),
        ("wrong version", doc(hdr, raw_arr, v=2), False),
        ("header field missing", doc({k: v for k, v in hdr.items() if k != "node"}, raw_arr), False),
        ("header field of wrong type", doc({**hdr, "attempt": "0"}, raw_arr), False),
        ("unknown kind", doc({**hdr, "kind": "exec"}, raw_arr), False),
        ("dtype object", doc(hdr, {**raw_arr, "material": {**raw_arr["material"], "dtype": "|O"}}), False),
        ("dtype big-endian", doc(hdr, {**raw_arr, "position": {**raw_arr["position"], "dtype": ">f8"}}), False),
        ("rank 4", doc(hdr, {**raw_arr, "position": {**raw_arr["position"], "shape": [N, 3, 1, 1]}}), False),
        ("shape larger than data", doc(hdr, {**raw_arr, "position": {**raw_arr["position"], "shape": [N * 2, 3]}}), False),
        ("shape 2^40-1 rows", doc(hdr, {**raw_arr, "position": {**raw_arr["position"], "shape": [2**40 - 1, 3]}}), False),
        ("negative shape", doc(hdr, {**raw_arr, "position": {**raw_arr["position"], "shape": [-N, 3]}}), False),
        ("10^5 arrays", msgpack.packb({"v": 1, "h": hdr, "a": {str(i): 0 for i in range(100000)}, "m": {}}), False),
        ("bundle for another network", req(ok, network="other"), False),
        ("bundle for another node", req(ok, node="other"), False),
        ("reply to a foreign stream", req(ok, reply_to=SessionKeys("other").reply("x")), False),
        ("field missing (material)", req({k: v for k, v in ok.items() if k != "material"}), True),
        ("material as float", req({**ok, "material": ok["material"].astype(np.float64)}), True),
        ("rows differ", req({**ok, "material": ok["material"][:-1]}), True),
        ("position (n, 2)", req({**ok, "position": ok["position"][:, :2].copy()}), True),
        ("material 2^31-1", req(changed("material", 3, 2**31 - 1)), True),
        ("material -5", req(changed("material", 0, -5)), True),
        ("material -1", req(changed("material", 7, -1)), True),
        (f"material {n_mat} (one past)", req(changed("material", 1, n_mat)), True),
        ("position NaN", req(changed("position", 2, [np.nan, 0, 0])), True),
        ("position 1e300", req(changed("position", 2, [1e300, 0, 0])), True),
        ("wo inf", req(changed("wo", 5, [np.inf, 0, 0])), True),
        ("normal of length 2", req(changed("normal", 4, [0, 0, 2.0])), True),
        ("wo zero", req(changed("wo", 9, [0, 0, 0.0])), True),
    ]
    return out


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def main() -> None:
    doc_ = yaml.safe_load((REPO / "examples" / "cornell-box" / "scene.yaml").read_text())
    doc_["camera"]["width"] = doc_["camera"]["height"] = 32
    sp = Path(os.environ.get("TMPDIR", "/tmp")) / f"hostile-{os.getpid()}.yaml"
    sp.write_text(yaml.safe_dump(doc_))
    scene = load_scene(sp)
    m = parse_manifest({"network": "hostile", "output": "pt",
                        "nodes": {"pt": {"op": "pathtrace", "placement": "cluster", "replicas": 2,
                                         "params": {"max_diffuse_bounces": 3}}}})
    st = RenderSettings(spp=4, seed=3, tile_size=8, threads=2)
    net = build_network(m, scene, seed=st.seed)
    net.setup()
    ref = Renderer(scene, net, st).render().image
    print(f"load average {os.getloadavg()[0]:.1f}")
    with LocalCluster(workers=2) as c:
        workers = c.workers.procs
        opts = ClusterOptions(idle_ms=1000, slot_ttl_ms=1500)
        coord = FrameDispatcher(c.url, opts, local_renderer=True)
        s = coord.open(coord.store(sp, scene), m, st)
        try:
            s.wait_ready()
            r = connect(c.url)
            ch = Channel(r, s.keys, "hostile", caller="hostile-bench")
            rss0 = [rss_kb(p.pid) for p in workers]
            rows = []
            for i, (name, payload, trusted) in enumerate(cases(s.keys, "hostile", len(scene.materials.kind))):
                before = r.xlen(s.keys.dead)
                t0 = time.monotonic()
                r.xadd(s.keys.replica("pt", i % 2), {b"b": payload})
                while r.xlen(s.keys.dead) == before and time.monotonic() - t0 < 60:
                    time.sleep(0.005)
                dt = time.monotonic() - t0
                entries = r.xrevrange(s.keys.dead, count=1)
                f = entries[0][1] if entries and r.xlen(s.keys.dead) > before else {}
                rows.append((name, f.get(b"reason", b"(none: not dead-lettered in 60 s)").decode()[:96],
                             f.get(b"delivered", b"-").decode(), dt, trusted))
            deadline = time.monotonic() + 10   # error replies name bundles this caller never sent
            while ch.stats.duplicates < sum(r_[4] for r_ in rows) and time.monotonic() < deadline:
                time.sleep(0.01)
            replies = ch.stats.duplicates
            alive = [p.poll() is None for p in workers]
            rss1 = [rss_kb(p.pid) if a else 0 for p, a in zip(workers, alive)]
            t0 = time.monotonic()
            img = s.render_frame().image
            frame_s = time.monotonic() - t0
            ch.close()
        finally:
            s.close()
    print(f"{'case':32} {'deliv':>5} {'s':>6}  dead-letter reason")
    for name, reason, delivered, dt, _ in rows:
        print(f"{name:32} {delivered:>5} {dt:6.3f}  {reason}")
    n = len(rows)
    dead = sum(1 for r_ in rows if r_[2] != "-")
    at_once = sum(1 for r_ in rows if r_[2] == "1")
    print(f"\n{n} hostile bundles: {dead} dead-lettered ({at_once} at the first delivery), "
          f"max {max(r_[3] for r_ in rows):.3f} s, median {sorted(r_[3] for r_ in rows)[n // 2]:.3f} s each")
    print(f"error replies written for callers: {replies} (of {sum(r_[4] for r_ in rows)} bundles with a trusted header)")
    print(f"workers alive after: {sum(alive)}/{len(alive)}; RSS before {rss0} kB, after {rss1} kB")
    differ = int((img != ref).any(axis=2).sum())
    print(f"frame after the attack: {frame_s:.2f} s, {differ} pixels differ from the embedded render")
    sp.unlink()


if __name__ == "__main__":
    main()
