"""lightnet: a renderer whose lighting is a network of LightOps."""

__version__ = "0.1.0"
