"""The cluster: worker processes (LightOp, mux, renderer), the frame protocol that drives one frame
over Redis, sessions, the scene store, the tile wire and ``lightnet serve``."""
