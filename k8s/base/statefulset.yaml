# mapalign-server replicas. A StatefulSet, not a Deployment: each pod has a stable ordinal (the key
# of fusion ownership, see configmap.yaml) and its own cache volume (map indexes and the fused-map
# snapshots of the maps it owns), so a restarted owner resumes its fused maps.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: mapalign
  labels:
    app.kubernetes.io/name: mapalign
    app.kubernetes.io/component: server
spec:
  serviceName: mapalign-headless
  replicas: 2
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: mapalign
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mapalign
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
        # Measured (docs/deployment.md, Resources; docs/results/resources/server-rss.json): peak
        # RSS of a server holding one 617k-point map (the simulated outdoor site) through a cold
        # start, which builds the index: 452 MiB (a warm start from the cache: 200 MiB). The
        # memory request must cover this per map in `maps` (tests/deploy_k8s/validate.mjs checks
        # it); the limit leaves room for larger maps.
        mapalign.io/measured-peak-rss-mib-per-map: "452"
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: server
          image: mapalign
          imagePullPolicy: IfNotPresent
          args:
            - --listen=0.0.0.0:50051
            - --health-listen=0.0.0.0:50052
            - --metrics=0.0.0.0:9464
            - --cache-dir=/var/cache/mapalign
            - --map-root=/maps
            - --workers=2
            - --max-queue=8
            - --threads=1
            - --shutdown-grace=20
            - --tls-cert=/etc/mapalign/tls/tls.crt
            - --tls-key=/etc/mapalign/tls/tls.key
            - --tokens=/etc/mapalign/tokens/tokens
          env:
            - name: MAPALIGN_MAPS_FILE
              value: /etc/mapalign/config/maps
            - name: MAPALIGN_FUSION_FILE
              value: /etc/mapalign/config/fusion-owners
            - name: MAPALIGN_HEALTH_ADDR
              value: 127.0.0.1:50052
          ports:
            - name: grpc
              containerPort: 50051
            - name: health
              containerPort: 50052
            - name: metrics
              containerPort: 9464
          # Native gRPC probes (grpc.health.v1) on the plaintext health-only port: the kubelet's
          # gRPC probe cannot do TLS. NOT_SERVING until every map is READY, and during shutdown.
          startupProbe:
            grpc:
              port: 50052
            periodSeconds: 10
            failureThreshold: 60   # a cold start builds the map indexes: up to 10 min
          readinessProbe:
            grpc:
              port: 50052
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50052
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/mapalign/config
              readOnly: true
            - name: tls
              mountPath: /etc/mapalign/tls
              readOnly: true
            - name: tokens
              mountPath: /etc/mapalign/tokens
              readOnly: true
            - name: maps
              mountPath: /maps
              readOnly: true
            - name: feature-cache
              mountPath: /var/cache/mapalign
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: mapalign-config
        - name: tls
          secret:
            secretName: mapalign-tls
        - name: tokens
          secret:
            secretName: mapalign-tokens
        - name: maps
          persistentVolumeClaim:
            claimName: mapalign-maps
            readOnly: true
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
  volumeClaimTemplates:
    - metadata:
        name: feature-cache
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
