# Full global illumination by photon mapping: direct light by shadow rays, caustics (L S+ D) from a
# caustic map, and everything with two or more diffuse vertices from a global map that skips each
# photon's first diffuse hit, so every light path is counted exactly once. Caustic photons are
# aimed at mirrors and glass (projection maps); radii are fractions of the scene's diagonal.
# The global map precomputes its k = 200 estimate at every 16th photon (Christensen 1999), so a
# camera hit costs one nearest-site lookup: the render is ~6x faster at the same RMSE against the
# Cornell box reference (0.02850 against 0.02853 at 256x256, 16 spp; docs/photonmap.md).
# The caustic map is gi.yaml's (200k photons, k = 50): with caustics.yaml's 500k and k = 100 its
# lookups were half of photon-gi's render time.
network: photon-gi
output: total
nodes:
  direct:
    op: direct
    params: {samples: 1}
  caustic:
    op: photonmap
    params: {map: caustic, photons: 200000, k: 50, max_radius: {scene: 0.01}, filter: cone}
  global:
    op: photonmap
    params: {map: global, exclude_direct: true, photons: 500000, k: 200, max_radius: {scene: 0.058}, filter: cone,
             precompute: true, precompute_stride: 16}
  total:
    op: combine
    inputs: [direct, caustic, global]
