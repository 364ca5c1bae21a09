"""Lighting networks: manifests (which LightOps, how connected, where they run) and their builder."""

from .builder import Network, build_network
from .manifest import Manifest, NodeSpec, load_manifest, parse_manifest

__all__ = ["Manifest", "Network", "NodeSpec", "build_network", "load_manifest", "parse_manifest"]
