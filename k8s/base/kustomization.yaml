# mapalign on Kubernetes: the base (one site, two replicas). Render: `kubectl kustomize k8s/base`.
# Validated in CI by tests/deploy_k8s_test.sh (kubernetes-models schemas + single-writer checks).
# Needs two Secrets created out of band (never committed):
#   kubectl create secret tls mapalign-tls --cert=server.crt --key=server.key
#   kubectl create secret generic mapalign-tokens --from-file=tokens=tokens.txt
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: mapalign
    includeSelectors: false
    includeTemplates: true
images:
  - name: mapalign
    newTag: "0.1.0"
resources:
  - configmap.yaml
  - pvc.yaml
  - service.yaml
  - statefulset.yaml
  - hpa.yaml
  - pdb.yaml
