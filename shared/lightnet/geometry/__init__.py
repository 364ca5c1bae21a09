"""Ray-scene intersection: Embree triangles plus analytic spheres, batched over ray arrays."""

from .hits import Hits
from .raytracer import RayTracer

__all__ = ["Hits", "RayTracer"]
