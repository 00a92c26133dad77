# A command centre serving a large site: more maps, fused-map ownership spread over four owner
# ordinals, more replicas (HPA 4-8), larger volumes and memory. Render:
# `kubectl kustomize k8s/overlays/large-site`.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: mapalign-large-site
resources:
  - ../../base
  - namespace.yaml
patches:
  - target:
      kind: ConfigMap
      name: mapalign-config
    # `|` (not `|-`): the last value keeps its final newline in every YAML reader.
    patch: |
      - op: replace
        path: /data/maps
        value: |
          north=/maps/north/uav.las
          south=/maps/south/uav.las
          east=/maps/east/uav.ply
          west=/maps/west/uav.ply
          depot=/maps/depot/uav.pcd
          tunnel=/maps/tunnel/uav.pcd
      - op: replace
        path: /data/fusion-owners
        value: |
          north 0
          south 1
          east 2
          west 3
          depot 0
          tunnel 1
  - target:
      kind: StatefulSet
      name: mapalign
    patch: |-
      - op: replace
        path: /spec/replicas
        value: 4
      - op: replace
        path: /spec/template/spec/containers/0/resources/requests/memory
        value: 3Gi
      - op: replace
        path: /spec/template/spec/containers/0/resources/limits/memory
        value: 6Gi
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 50Gi
  - target:
      kind: HorizontalPodAutoscaler
      name: mapalign
    patch: |-
      - op: replace
        path: /spec/minReplicas
        value: 4
      - op: replace
        path: /spec/maxReplicas
        value: 8
  - target:
      kind: PersistentVolumeClaim
      name: mapalign-maps
    patch: |-
      - op: replace
        path: /spec/resources/requests/storage
        value: 200Gi
