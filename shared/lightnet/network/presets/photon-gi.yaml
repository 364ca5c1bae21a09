# Full global illumination by photon mapping: direct light by shadow rays, caustics (L S+ D) from a
# caustic map, and everything with two or more diffuse vertices from a global map that skips each
# photon's first diffuse hit, so every light path is counted exactly once. Caustic photons are
# aimed at mirrors and glass (projection maps); radii are fractions of the scene's diagonal.
network: photon-gi
output: total
nodes:
  direct:
    op: direct
    params: {samples: 1}
  caustic:
    op: photonmap
    params: {map: caustic, photons: 500000, k: 100, max_radius: {scene: 0.008}, filter: cone}
  global:
    op: photonmap
    params: {map: global, exclude_direct: true, photons: 500000, k: 200, max_radius: {scene: 0.058}, filter: cone}
  total:
    op: combine
    inputs: [direct, caustic, global]
