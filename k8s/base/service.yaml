# mapalign: one stable address for Align calls and metrics. gRPC keeps one HTTP/2 connection, so a
# ClusterIP balances connections, not calls; clients that want per-call balancing use
# dns:///mapalign-headless:50051 with the round_robin policy.
apiVersion: v1
kind: Service
metadata:
  name: mapalign
  labels:
    app.kubernetes.io/name: mapalign
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: mapalign
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: metrics
      port: 9464
      targetPort: metrics
---
# mapalign-headless: per-pod DNS names (mapalign-0.mapalign-headless, ...) for routing a map's
# Localize sessions and fused-map reads to its owner, and for client-side round_robin.
apiVersion: v1
kind: Service
metadata:
  name: mapalign-headless
  labels:
    app.kubernetes.io/name: mapalign
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: mapalign
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
