apiVersion: v2
name: lightnet
description: >-
  lightnet on Kubernetes: the coordinator's HTTP API, renderer, lightop and mux workers over Redis
  Streams, with Redis as a StatefulSet (or an existing Redis).
type: application
version: 0.1.0
appVersion: "0.1.0"
keywords: [rendering, global-illumination, redis-streams]
