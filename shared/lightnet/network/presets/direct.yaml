# Emitted light seen directly (added by the renderer) plus one bounce of direct light.
network: direct
output: direct
nodes:
  direct:
    op: direct
    params: {samples: 1}
