# Emitted + direct light + caustics from a caustic photon map (L S+ D paths): the light paths of
# pathtrace with max_diffuse_bounces: 1, with the caustic term density-estimated instead of sampled.
network: caustics
output: total
nodes:
  direct:
    op: direct
    params: {samples: 1}
  caustic:
    op: photonmap
    params: {map: caustic, photons: 1000000, k: 100, max_radius: {scene: 0.0145}, filter: cone}
  total:
    op: combine
    inputs: [direct, caustic]
