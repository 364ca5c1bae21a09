"""Services: the processes of a cluster (coordinator, LightOp workers, muxes, renderers) and their CLI."""
