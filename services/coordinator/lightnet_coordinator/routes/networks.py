"""Networks: the presets this coordinator ships, and a manifest checked without running it."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool

from lightnet import documents
from lightnet.errors import LightnetError
from lightnet.jobs.store import graph
from lightnet.network.manifest import Manifest, load_manifest, parse_manifest
from lightnet.network.presets import preset_names, preset_path

from .. import models
from ..errors import validation_under
from .common import COMMON, UNSUPPORTED, YAML_TYPES, content_type, unsupported

log = logging.getLogger("lightnet.coordinator.api")
router = APIRouter(tags=["networks"])

MANIFEST_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"type": "object", "additionalProperties": True}},
    "application/yaml": {"schema": {"type": "string"}}}}}


def _network(name: str, m: Manifest) -> dict:
    """A manifest as the API shows it (``models.Network``)."""
    return {"name": name, "output": m.output, "seed": m.seed, "nodes": graph(m)}


@router.get("/networks", response_model=models.NetworkList, responses=COMMON)
def get_networks():
    out = []
    for name in preset_names():
        try:
            m = load_manifest(preset_path(name))
        except LightnetError as exc:
            log.warning("preset %s: %s", name, exc)
            continue
        out.append(_network(name, m))
    return {"networks": out}


@router.post("/networks/validate", response_model=models.Network, openapi_extra=MANIFEST_BODY,
             responses={**COMMON, **UNSUPPORTED})
async def validate_network(request: Request):
    ctype = content_type(request)
    body = await request.body()
    if ctype not in ("application/json", *YAML_TYPES):
        raise unsupported(ctype, "application/json or application/yaml")

    def parse() -> Manifest:
        # the one document reader: UTF-8, bounded alias expansion and depth, no duplicate keys
        doc = documents.parse_document(body, "manifest", "manifest", ctype == "application/json")
        return parse_manifest(doc, "manifest")

    with validation_under(""):
        m = await run_in_threadpool(parse)
    return _network(m.name, m)
