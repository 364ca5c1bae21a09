# Unbiased reference: full global illumination by path tracing from every camera hit.
network: pathtrace
output: pathtrace
nodes:
  pathtrace:
    op: pathtrace
    params: {rr_depth: 5}
