# The UAV maps, shared read-only by every replica (an operator fills it, e.g. from a job or NFS).
# Each replica's own feature cache and fused-map snapshots live on its volumeClaimTemplate.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mapalign-maps
  labels:
    app.kubernetes.io/name: mapalign
spec:
  accessModes: ["ReadOnlyMany"]
  resources:
    requests:
      storage: 20Gi
