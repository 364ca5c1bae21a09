# The reference for networks/caustics.yaml: path tracing with one diffuse vertex (next-event
# estimation there, then specular chains only), i.e. emitted + direct + L S+ D caustics, the same
# light paths the caustic photon map carries.
network: caustics-reference
output: pathtrace
nodes:
  pathtrace:
    op: pathtrace
    params: {max_diffuse_bounces: 1}
