"""Integrity of what travels through Redis, for clusters whose Redis others can write to.

With a cluster key (environment ``LIGHTNET_CLUSTER_KEY``, or a file named by
``LIGHTNET_CLUSTER_KEY_FILE``), every signed payload (bundles, replies, tile results, setup
results, session records, tiles, setup reports) is ``MAGIC + HMAC-SHA256(key, body) + body``, and
receivers refuse what is unsigned or whose tag does not match (compared in constant time). Without
a key nothing is signed and nothing is checked, as before. Every process of a cluster must have
the same key: a worker without it cannot read a signed session, and one with it ignores unsigned
sessions.

This is integrity, not secrecy: bodies stay readable to whoever can read the Redis (use TLS and
ACLs for that, see docs/security.md). A replayed message is not detected by the tag alone; bundle
ids are random (``secrets``) and replies to a bundle no longer pending are dropped.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
from pathlib import Path

from .. import settings
from ..errors import IntegrityError  # noqa: F401 - it lives in errors.py; importable from here as before

MAGIC = b"LNS1"
TAG = 32
ENV_KEY = settings.CLUSTER_KEY.name
ENV_KEY_FILE = settings.CLUSTER_KEY_FILE.name
MIN_KEY_BYTES = 16


@functools.lru_cache(maxsize=8)
def _key_from_file(path: Path) -> bytes:
    try:
        key = Path(path).read_bytes().strip()
    except OSError as exc:
        raise IntegrityError(f"{ENV_KEY_FILE}: cannot read {path}: {exc.strerror}") from None
    return key


def cluster_key() -> bytes | None:
    """The cluster key from the environment, or None when the cluster runs unsigned."""
    text, path = settings.CLUSTER_KEY.get(), settings.CLUSTER_KEY_FILE.get()
    key = text.encode() if text is not None else _key_from_file(path) if path is not None else None
    if key is None or key == b"":
        return None
    if len(key) < MIN_KEY_BYTES:
        raise IntegrityError(f"{ENV_KEY}: a cluster key needs at least {MIN_KEY_BYTES} bytes, got {len(key)} "
                             f"(make one with: python -c 'import secrets; print(secrets.token_hex(32))')")
    return key


def sign(body: bytes, key: bytes | None = None) -> bytes:
    """``body`` with its tag in front, if a cluster key is set; else ``body`` itself."""
    key = cluster_key() if key is None else key
    if key is None:
        return body
    return MAGIC + hmac.new(key, body, hashlib.sha256).digest() + body


def verify(raw, what: str = "message", key: bytes | None = None):
    """The body of a signed ``raw``; raises IntegrityError if a key is set and ``raw`` is unsigned
    or forged. Without a key, ``raw`` is returned unchanged. Keeps ``raw``'s buffer (no copy of
    the body for ``memoryview`` input)."""
    key = cluster_key() if key is None else key
    if key is None:
        return raw
    view = memoryview(raw)
    if len(view) < len(MAGIC) + TAG or bytes(view[:len(MAGIC)]) != MAGIC:
        raise IntegrityError(f"{what}: unsigned, but this cluster requires signatures ({ENV_KEY} is set)")
    tag, body = view[len(MAGIC):len(MAGIC) + TAG], view[len(MAGIC) + TAG:]
    if not hmac.compare_digest(hmac.new(key, body, hashlib.sha256).digest(), bytes(tag)):
        raise IntegrityError(f"{what}: bad signature (forged, altered, or signed with another cluster key)")
    return body
