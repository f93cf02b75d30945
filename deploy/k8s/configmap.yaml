# locd's settings as LOCD_* environment variables (docs/operations.md lists every flag).
apiVersion: v1
kind: ConfigMap
metadata:
  name: locd-config
  labels:
    app.kubernetes.io/name: locd
data:
  LOCD_LISTEN: "0.0.0.0:50051"         # gRPC: API, grpc.health.v1 (the probes), reflection
  LOCD_HTTP_LISTEN: "0.0.0.0:9464"     # HTTP: /metrics (no key: the NetworkPolicy keeps it internal)
  LOCD_ALLOW_PLAINTEXT: "true"         # plaintext inside the cluster; TLS at the ingress / mesh
  LOCD_DATA_DIR: /var/lib/locd/data    # on the PVC mounted at /var/lib/locd (lost+found stays outside)
  LOCD_SYNC: always                    # an ack means fsynced
  LOCD_SHUTDOWN_GRACE_MS: "10000"      # < terminationGracePeriodSeconds (30 s) of the StatefulSet
  LOCD_WORKERS: "2"                    # = the CPU limit
  LOCD_LOG_FORMAT: json
