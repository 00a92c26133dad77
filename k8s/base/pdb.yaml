# One pod at a time may be evicted: each fused-map owner is a single pod, so a drain takes owners
# down one by one (their fused maps are saved at SIGTERM and reloaded from the cache volume).
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: mapalign
  labels:
    app.kubernetes.io/name: mapalign
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: mapalign
      app.kubernetes.io/component: server
