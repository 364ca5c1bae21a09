# openAPIV3Schema of prometheus-operator's ServiceMonitor CRD (monitoring.coreos.com/v1), from
# prometheus-operator/prometheus-operator example/prometheus-operator-crd/monitoring.coreos.com_servicemonitors.yaml
# (operator 0.93.0, commit 6adcebc5076c34f4f55f8f5f7b1e528929373ac7), descriptions removed.
# Copyright The prometheus-operator Authors. Licensed under the Apache License, Version 2.0; see
# LICENSE-prometheus-operator.txt.
properties:
  apiVersion:
    type: string
  kind:
    type: string
  metadata:
    type: object
  spec:
    properties:
      attachMetadata:
        properties:
          node:
            type: boolean
        type: object
      bodySizeLimit:
        pattern: (^0|([0-9]*[.])?[0-9]+((K|M|G|T|E|P)i?)?B)$
        type: string
      convertClassicHistogramsToNHCB:
        type: boolean
      endpoints:
        items:
          properties:
            authorization:
              properties:
                credentials:
                  properties:
                    key:
                      type: string
                    name:
                      default: ''
                      type: string
                    optional:
                      type: boolean
                  required:
                  - key
                  type: object
                  x-kubernetes-map-type: atomic
                type:
                  type: string
              type: object
            basicAuth:
              properties:
                password:
                  properties:
                    key:
                      type: string
                    name:
                      default: ''
                      type: string
                    optional:
                      type: boolean
                  required:
                  - key
                  type: object
                  x-kubernetes-map-type: atomic
                username:
                  properties:
                    key:
                      type: string
                    name:
                      default: ''
                      type: string
                    optional:
                      type: boolean
                  required:
                  - key
                  type: object
                  x-kubernetes-map-type: atomic
              type: object
            bearerTokenFile:
              type: string
            bearerTokenSecret:
              properties:
                key:
                  type: string
                name:
                  default: ''
                  type: string
                optional:
                  type: boolean
              required:
              - key
              type: object
              x-kubernetes-map-type: atomic
            enableHttp2:
              type: boolean
            filterRunning:
              type: boolean
            followRedirects:
              type: boolean
            honorLabels:
              type: boolean
            honorTimestamps:
              type: boolean
            interval:
              pattern: ^(0|(([0-9]+)y)?(([0-9]+)w)?(([0-9]+)d)?(([0-9]+)h)?(([0-9]+)m)?(([0-9]+)s)?(([0-9]+)ms)?)$
              type: string
            metricRelabelings:
              items:
                properties:
                  action:
                    default: replace
                    enum:
                    - replace
                    - Replace
                    - keep
                    - Keep
                    - drop
                    - Drop
                    - hashmod
                    - HashMod
                    - labelmap
                    - LabelMap
                    - labeldrop
                    - LabelDrop
                    - labelkeep
                    - LabelKeep
                    - lowercase
                    - Lowercase
                    - uppercase
                    - Uppercase
                    - keepequal
                    - KeepEqual
                    - dropequal
                    - DropEqual
                    type: string
                  modulus:
                    format: int64
                    minimum: 0
                    type: integer
                  regex:
                    type: string
                  replacement:
                    type: string
                  separator:
                    type: string
                  sourceLabels:
                    items:
                      type: string
                    type: array
                  targetLabel:
                    type: string
                type: object
              type: array
            noProxy:
              type: string
            oauth2:
              properties:
                clientId:
                  properties:
                    configMap:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                    secret:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                  type: object
                clientSecret:
                  properties:
                    key:
                      type: string
                    name:
                      default: ''
                      type: string
                    optional:
                      type: boolean
                  required:
                  - key
                  type: object
                  x-kubernetes-map-type: atomic
                endpointParams:
                  additionalProperties:
                    type: string
                  type: object
                noProxy:
                  type: string
                proxyConnectHeader:
                  additionalProperties:
                    items:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                    type: array
                  type: object
                  x-kubernetes-map-type: atomic
                proxyFromEnvironment:
                  type: boolean
                proxyUrl:
                  pattern: ^(http|https|socks5)://.+$
                  type: string
                scopes:
                  items:
                    type: string
                  type: array
                tlsConfig:
                  properties:
                    ca:
                      properties:
                        configMap:
                          properties:
                            key:
                              type: string
                            name:
                              default: ''
                              type: string
                            optional:
                              type: boolean
                          required:
                          - key
                          type: object
                          x-kubernetes-map-type: atomic
                        secret:
                          properties:
                            key:
                              type: string
                            name:
                              default: ''
                              type: string
                            optional:
                              type: boolean
                          required:
                          - key
                          type: object
                          x-kubernetes-map-type: atomic
                      type: object
                    cert:
                      properties:
                        configMap:
                          properties:
                            key:
                              type: string
                            name:
                              default: ''
                              type: string
                            optional:
                              type: boolean
                          required:
                          - key
                          type: object
                          x-kubernetes-map-type: atomic
                        secret:
                          properties:
                            key:
                              type: string
                            name:
                              default: ''
                              type: string
                            optional:
                              type: boolean
                          required:
                          - key
                          type: object
                          x-kubernetes-map-type: atomic
                      type: object
                    insecureSkipVerify:
                      type: boolean
                    keySecret:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                    maxVersion:
                      enum:
                      - TLS10
                      - TLS11
                      - TLS12
                      - TLS13
                      type: string
                    minVersion:
                      enum:
                      - TLS10
                      - TLS11
                      - TLS12
                      - TLS13
                      type: string
                    serverName:
                      type: string
                  type: object
                tokenUrl:
                  pattern: ^(http|https)://.+$
                  type: string
              required:
              - clientId
              - clientSecret
              - tokenUrl
              type: object
            params:
              additionalProperties:
                items:
                  type: string
                type: array
              type: object
            path:
              type: string
            port:
              type: string
            proxyConnectHeader:
              additionalProperties:
                items:
                  properties:
                    key:
                      type: string
                    name:
                      default: ''
                      type: string
                    optional:
                      type: boolean
                  required:
                  - key
                  type: object
                  x-kubernetes-map-type: atomic
                type: array
              type: object
              x-kubernetes-map-type: atomic
            proxyFromEnvironment:
              type: boolean
            proxyUrl:
              pattern: ^(http|https|socks5)://.+$
              type: string
            relabelings:
              items:
                properties:
                  action:
                    default: replace
                    enum:
                    - replace
                    - Replace
                    - keep
                    - Keep
                    - drop
                    - Drop
                    - hashmod
                    - HashMod
                    - labelmap
                    - LabelMap
                    - labeldrop
                    - LabelDrop
                    - labelkeep
                    - LabelKeep
                    - lowercase
                    - Lowercase
                    - uppercase
                    - Uppercase
                    - keepequal
                    - KeepEqual
                    - dropequal
                    - DropEqual
                    type: string
                  modulus:
                    format: int64
                    minimum: 0
                    type: integer
                  regex:
                    type: string
                  replacement:
                    type: string
                  separator:
                    type: string
                  sourceLabels:
                    items:
                      type: string
                    type: array
                  targetLabel:
                    type: string
                type: object
              type: array
            scheme:
              enum:
              - http
              - https
              - HTTP
              - HTTPS
              type: string
            scrapeTimeout:
              pattern: ^(0|(([0-9]+)y)?(([0-9]+)w)?(([0-9]+)d)?(([0-9]+)h)?(([0-9]+)m)?(([0-9]+)s)?(([0-9]+)ms)?)$
              type: string
            targetPort:
              anyOf:
              - type: integer
              - type: string
              x-kubernetes-int-or-string: true
            tlsConfig:
              properties:
                ca:
                  properties:
                    configMap:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                    secret:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                  type: object
                caFile:
                  type: string
                cert:
                  properties:
                    configMap:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                    secret:
                      properties:
                        key:
                          type: string
                        name:
                          default: ''
                          type: string
                        optional:
                          type: boolean
                      required:
                      - key
                      type: object
                      x-kubernetes-map-type: atomic
                  type: object
                certFile:
                  type: string
                insecureSkipVerify:
                  type: boolean
                keyFile:
                  type: string
                keySecret:
                  properties:
                    key:
                      type: string
                    name:
                      default: ''
                      type: string
                    optional:
                      type: boolean
                  required:
                  - key
                  type: object
                  x-kubernetes-map-type: atomic
                maxVersion:
                  enum:
                  - TLS10
                  - TLS11
                  - TLS12
                  - TLS13
                  type: string
                minVersion:
                  enum:
                  - TLS10
                  - TLS11
                  - TLS12
                  - TLS13
                  type: string
                serverName:
                  type: string
              type: object
            trackTimestampsStaleness:
              type: boolean
          type: object
        type: array
      fallbackScrapeProtocol:
        enum:
        - PrometheusProto
        - OpenMetricsText0.0.1
        - OpenMetricsText1.0.0
        - PrometheusText0.0.4
        - PrometheusText1.0.0
        type: string
      jobLabel:
        type: string
      keepDroppedTargets:
        format: int64
        minimum: 0
        type: integer
      labelLimit:
        format: int64
        minimum: 0
        type: integer
      labelNameLengthLimit:
        format: int64
        minimum: 0
        type: integer
      labelValueLengthLimit:
        format: int64
        minimum: 0
        type: integer
      namespaceSelector:
        properties:
          any:
            type: boolean
          matchNames:
            items:
              type: string
            type: array
        type: object
      nativeHistogramBucketLimit:
        format: int64
        minimum: 0
        type: integer
      nativeHistogramMinBucketFactor:
        anyOf:
        - type: integer
        - type: string
        pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
        x-kubernetes-int-or-string: true
      podTargetLabels:
        items:
          type: string
        type: array
      sampleLimit:
        format: int64
        minimum: 0
        type: integer
      scrapeClass:
        minLength: 1
        type: string
      scrapeClassicHistograms:
        type: boolean
      scrapeNativeHistograms:
        type: boolean
      scrapeProtocols:
        items:
          enum:
          - PrometheusProto
          - OpenMetricsText0.0.1
          - OpenMetricsText1.0.0
          - PrometheusText0.0.4
          - PrometheusText1.0.0
          type: string
        type: array
        x-kubernetes-list-type: set
      selector:
        properties:
          matchExpressions:
            items:
              properties:
                key:
                  type: string
                operator:
                  type: string
                values:
                  items:
                    type: string
                  type: array
                  x-kubernetes-list-type: atomic
              required:
              - key
              - operator
              type: object
            type: array
            x-kubernetes-list-type: atomic
          matchLabels:
            additionalProperties:
              type: string
            type: object
        type: object
        x-kubernetes-map-type: atomic
      selectorMechanism:
        enum:
        - RelabelConfig
        - RoleSelector
        type: string
      serviceDiscoveryRole:
        enum:
        - Endpoints
        - EndpointSlice
        type: string
      targetLabels:
        items:
          type: string
        type: array
      targetLimit:
        format: int64
        minimum: 0
        type: integer
    required:
    - endpoints
    - selector
    type: object
  status:
    properties:
      bindings:
        items:
          properties:
            conditions:
              items:
                properties:
                  lastTransitionTime:
                    format: date-time
                    type: string
                  message:
                    type: string
                  observedGeneration:
                    format: int64
                    type: integer
                  reason:
                    type: string
                  status:
                    minLength: 1
                    type: string
                  type:
                    enum:
                    - Accepted
                    minLength: 1
                    type: string
                required:
                - lastTransitionTime
                - status
                - type
                type: object
              type: array
              x-kubernetes-list-map-keys:
              - type
              x-kubernetes-list-type: map
            group:
              enum:
              - monitoring.coreos.com
              type: string
            name:
              minLength: 1
              type: string
            namespace:
              minLength: 1
              type: string
            resource:
              enum:
              - prometheuses
              - prometheusagents
              - thanosrulers
              - alertmanagers
              type: string
          required:
          - group
          - name
          - namespace
          - resource
          type: object
        type: array
        x-kubernetes-list-map-keys:
        - group
        - resource
        - name
        - namespace
        x-kubernetes-list-type: map
    type: object
required:
- spec
type: object
