"""Distribution layer: the lighting network over Redis Streams, behind the unchanged LightOp facade.

Modules, one job each:
  codec     bundles on the wire (msgpack + raw little-endian arrays), checked on decode
  integrity HMAC tags on what travels through Redis, when a cluster key is set
  keys      the names of every Redis key a session uses
  link      Redis connections that reconnect with backoff
  channel   a caller's reply stream: send a bundle, get a future, drop duplicate replies
  blobs     a bundle asked of several nodes stored once, named by its requests
  batcher   packing facade calls into bundles, W bundles in flight (request-callback)
  target    one destination stream (a replica) with its window and load information
  proxy     the client half-wrapper (RemoteOp) and the multiplexer (Mux)
  worker    the consumer-group loop: ack after reply, reclaim, dead-letter
  host      the server half-wrapper: serve a LightOp's bundles from its streams
  slots     which worker holds which replica (heartbeated keys)
  guard     writes made only while their session lives
  fanout    setup tasks (photon chunks) spread over the replicas of a node
  placement the make_node hook: proxies for cluster nodes, real ops for the rest
  options   a session's tunables, published with it
  overlap   the renderer's CPU tokens, given back while a tile waits for lighting
"""
