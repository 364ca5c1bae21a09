# Emitted + direct light + caustics from a caustic photon map (L S+ D paths): the light paths of
# pathtrace with max_diffuse_bounces: 1, with the caustic term density-estimated instead of sampled.
# Caustic photons are shot only toward mirrors and glass (projection maps, the default), so about
# 90 % of those shot are stored on the caustics example; lengths are fractions of the scene's
# diagonal ({scene: f}), so the preset means the same at any scene unit.
network: caustics
output: total
nodes:
  direct:
    op: direct
    params: {samples: 1}
  caustic:
    op: photonmap
    params: {map: caustic, photons: 500000, k: 100, max_radius: {scene: 0.008}, filter: cone}
  total:
    op: combine
    inputs: [direct, caustic]
