"""Counter-based random streams and sample warps."""
