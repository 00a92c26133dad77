# Scale on CPU: alignments are CPU-bound (2 workers x 1 core each per pod). New ordinals own no
# fused map (fusion-owners) and serve Align only; minReplicas keeps every owner.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: mapalign
  labels:
    app.kubernetes.io/name: mapalign
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: StatefulSet
    name: mapalign
  minReplicas: 2
  maxReplicas: 4
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      # A new pod builds or loads its map indexes before it is ready: do not flap.
      stabilizationWindowSeconds: 600
