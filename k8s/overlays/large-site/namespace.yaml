apiVersion: v1
kind: Namespace
metadata:
  name: mapalign-large-site
  labels:
    app.kubernetes.io/name: mapalign
