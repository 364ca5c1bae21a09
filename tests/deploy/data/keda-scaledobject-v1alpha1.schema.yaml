# openAPIV3Schema of KEDA's ScaledObject CRD (keda.sh/v1alpha1), from kedacore/keda
# config/crd/bases/keda.sh_scaledobjects.yaml (KEDA 2.x, controller-gen v0.6.1).
# Copyright 2020 The KEDA Authors. Licensed under the Apache License, Version 2.0
# (http://www.apache.org/licenses/LICENSE-2.0); see LICENSE-keda.txt beside this file.
# Changed for lightnet: only spec.versions[0].schema.openAPIV3Schema is kept, its `description`
# fields are removed, and `status` is cut to `type: object` (never rendered by a chart);
# every type, format, required list and pattern of metadata and spec is as upstream.
type: object
required: [spec]
properties:
  apiVersion: {type: string}
  kind: {type: string}
  metadata: {type: object}
  status: {type: object}
  spec:
    type: object
    required: [scaleTargetRef, triggers]
    properties:
      advanced:
        type: object
        properties:
          horizontalPodAutoscalerConfig:
            type: object
            properties:
              behavior:
                type: object
                properties:
                  scaleDown: &hpaRules
                    type: object
                    properties:
                      policies:
                        type: array
                        items:
                          type: object
                          required: [periodSeconds, type, value]
                          properties:
                            periodSeconds: {type: integer, format: int32}
                            type: {type: string}
                            value: {type: integer, format: int32}
                      selectPolicy: {type: string}
                      stabilizationWindowSeconds: {type: integer, format: int32}
                  scaleUp: *hpaRules
          restoreToOriginalReplicaCount: {type: boolean}
      cooldownPeriod: {type: integer, format: int32}
      fallback:
        type: object
        required: [failureThreshold, replicas]
        properties:
          failureThreshold: {type: integer, format: int32}
          replicas: {type: integer, format: int32}
      idleReplicaCount: {type: integer, format: int32}
      maxReplicaCount: {type: integer, format: int32}
      minReplicaCount: {type: integer, format: int32}
      pollingInterval: {type: integer, format: int32}
      scaleTargetRef:
        type: object
        required: [name]
        properties:
          apiVersion: {type: string}
          envSourceContainerName: {type: string}
          kind: {type: string}
          name: {type: string}
      triggers:
        type: array
        items:
          type: object
          required: [metadata, type]
          properties:
            authenticationRef:
              type: object
              required: [name]
              properties:
                kind: {type: string}
                name: {type: string}
            metadata:
              type: object
              additionalProperties: {type: string}
            metricType: {type: string}
            name: {type: string}
            type: {type: string}
