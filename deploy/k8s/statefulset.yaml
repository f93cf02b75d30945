# locd replicas: each pod owns whole tenants (the proxy routes by x-tenant, proxy.yaml) and has
# its own PersistentVolumeClaim. Sizing (docs/performance.md, "Daemon ingest" and "Resident
# memory per device"; docs/operations.md "Kubernetes"): 1000 cekf vehicles at native rates
# (383 k events/s) took 0.82-0.83 of a core, and a device with a full history ~200 KiB
# (43 KiB after 5 s + ~160 KiB of history). These requests fit 1000 vehicles per replica.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: locd
  labels:
    app.kubernetes.io/name: locd
spec:
  serviceName: locd-headless
  replicas: 3
  podManagementPolicy: Parallel          # replicas are independent: no ordered start needed
  selector:
    matchLabels:
      app.kubernetes.io/name: locd
  template:
    metadata:
      labels:
        app.kubernetes.io/name: locd
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM -> locd drains streams for LOCD_SHUTDOWN_GRACE_MS (10 s), then flushes
      # snapshots and the store: 30 s leaves room before the kubelet's SIGKILL.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001                 # the image's locd user
        runAsGroup: 10001
        fsGroup: 10001                   # the PVC becomes writable by it
      containers:
        - name: locd
          image: registry.example.com/locd:0.1.0
          imagePullPolicy: IfNotPresent
          envFrom:
            - configMapRef:
                name: locd-config
          env:
            - name: LOCD_ADMIN_KEY_FILE
              value: /run/secrets/locd/admin-key
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          # Native gRPC probes on grpc.health.v1 (service ""): NOT_SERVING while recovering
          # the data dir and once shutdown begins. The startup probe allows a long recovery
          # (10,000 devices: a few seconds, docs/performance.md) before liveness counts.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 150          # up to 5 minutes
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"                     # 0.83 core measured for 1000 vehicles + headroom
              memory: 512Mi                # 1000 x ~200 KiB + daemon, RocksDB memtables and caches
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/locd
            - name: admin-key
              mountPath: /run/secrets/locd
              readOnly: true
      volumes:
        - name: admin-key
          secret:
            secretName: locd-admin-key
            defaultMode: 0440
            items:
              - key: admin-key
                path: admin-key
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi                  # ~125 kB per device with a full history + log (docs/performance.md)
