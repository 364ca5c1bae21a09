"""Render jobs: the store in Redis (records, queue, leases), the runner that drives them, their images,
scene intake and the limits of one job or upload."""
