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
# The indirect light converges (issue 22): each camera hit sends 4 final-gather rays (Jensen's
# final gather), and the light leaving their diffuse hits is the direct light and caustics there
# (inputs 2, 3) plus the cache's irradiance, so the frozen cache's error enters only after a second
# diffuse bounce and the rest is noise that falls with spp. Before, the cache was interpolated at the
# camera hit and its record-sized blotches were an error floor (Cornell box 64x64, 8x8-block p95
# 2.4 % at 16 spp, 2.2 % at 64). The records can then be cheaper (6 x 18 rays) and denser (a = 0.2:
# at 0.4 the interpolation at gather hits under a sphere left its contact shadow 3 % too bright);
# each limits its radius by its gradient (R <= E / |grad E|). direct keeps 1 shadow ray per
# request: it also serves the gather hits, where 4 made a 64-spp frame 1.3-1.9x slower (loaded
# machine) for 0.87 -> 0.81 % block p95 (docs/irradiance-gradients.md, "Convergence"). batch_rays 65536: the record batches'
# bundles no larger than the gather's (memory estimate; records do not depend on the cut).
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
    params: {a: 0.2, M: 6, N: 18, gradient_limit: true, final_gather: 4, batch_rays: 65536}
    inputs: [gather, direct, caustics]
  total:
    op: combine
    inputs: [direct, caustics, indirect]
