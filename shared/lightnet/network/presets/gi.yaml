# Global illumination the way the paper's example network does it: direct light by shadow rays,
# caustics (L S+ D) from a caustic photon map, and the rest of the indirect light from an
# irradiance cache with gradients (Ward & Heckbert 1992) whose hemisphere rays ask, at their hits,
# for direct light, caustics and the global photon map without its first diffuse hits (a final
# gather; caustics are in the gather because exclude_direct also drops first hits reached through
# glass, so L S+ D D paths would otherwise be missed in scenes with specular objects).
# Every light path is counted once: emitted (renderer) + direct + caustic + indirect diffuse.
# The global map precomputes irradiance at every 8th stored photon (Christensen 1999), so each of
# the gather's lookups is one nearest-site query instead of k = 30 nearest photons (docs/photonmap.md).
# In a scene without mirrors or glass (the Cornell box) the caustic map is empty and shoots nothing
# (and says so once); elsewhere its photons are aimed at the mirrors and glass (projection maps).
# Radii are fractions of the scene's diagonal ({scene: f}), the same at any scene unit.
# chunk_size 50000: the global map in two equal setup tasks (the map does not depend on it).
# The cache limits each record's radius by its gradient (R <= E / |grad E|) and takes 10 x 30 rays
# per record: on the Cornell box at 25 spp that halves the 8x8-block error p95 (8.0 % -> 4.1 %,
# bench/equal_quality.py) for ~0.3 s more setup; RMSE is unchanged (docs/irradiance-gradients.md).
network: gi
output: total
nodes:
  direct:
    op: direct
    params: {samples: 1}
  caustics:
    op: photonmap
    params: {map: caustic, photons: 200000, k: 50, max_radius: {scene: 0.01}, filter: cone}
  global:
    op: photonmap
    params: {map: global, exclude_direct: true, photons: 100000, k: 30, max_radius: {scene: 0.058}, filter: cone,
             precompute: true, precompute_stride: 8, chunk_size: 50000}
  gather:
    op: combine
    inputs: [direct, caustics, global]
  indirect:
    op: irradiance_gradients
    params: {a: 0.4, M: 10, N: 30, gradient_limit: true}
    inputs: [gather]
  total:
    op: combine
    inputs: [direct, caustics, indirect]
