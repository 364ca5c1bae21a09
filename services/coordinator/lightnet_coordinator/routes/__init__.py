"""The API's routers, one per resource; ``create_app`` includes them (the /v1 ones behind the token)."""

from . import cluster, events, health, images, jobs, networks, scenes

# in this order in the OpenAPI document (as the routes were always listed)
V1 = (scenes.router, networks.router, jobs.router, images.router, events.router, cluster.router)
ROOT = (health.router,)

__all__ = ["ROOT", "V1"]
