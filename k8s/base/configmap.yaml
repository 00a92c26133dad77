# What each replica serves. Every replica loads every map in `maps` (Align is stateless and scales
# out); the fused map of each map has exactly one writer: the ordinal named in `fusion-owners`
# (deploy/entrypoint.sh turns that into --fusion-maps for the pod). Robots run their Localize
# sessions (which feed the fused map) against the owner, mapalign-<ordinal>.mapalign-headless.
apiVersion: v1
kind: ConfigMap
metadata:
  name: mapalign-config
  labels:
    app.kubernetes.io/name: mapalign
data:
  # ID=PATH, paths on the read-only maps volume.
  maps: |
    site-a=/maps/site-a/uav.ply
    site-b=/maps/site-b/uav.ply
  # MAP_ID ORDINAL: the one replica that writes the map's fused OctoMap. Ordinals must stay below
  # the HPA's minReplicas so an owner is never scaled away.
  fusion-owners: |
    site-a 0
    site-b 1
