# locd with a named volume, its health check and the metrics port (docs/operations.md
# "Container image"). podman-compose / docker compose:
#   echo -n "$(openssl rand -hex 24)" > deploy/locd-admin.key     # the global admin key, >= 16 chars
#   docker compose -f deploy/compose.yaml up -d
#   locctl --server 127.0.0.1:50051 health
#   curl -s 127.0.0.1:9464/metrics | grep locd_
# Both ports are published on the host's loopback only; put TLS (or a mesh) in front before
# publishing the gRPC port further, and keep /metrics (no key) on an internal network.
name: locd
services:
  locd:
    image: localhost/locd:dev
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    environment:
      LOCD_ALLOW_PLAINTEXT: "true"        # plaintext inside the container network (see above)
      LOCD_ADMIN_KEY_FILE: /run/secrets/locd-admin-key
      LOCD_SHUTDOWN_GRACE_MS: "5000"
      LOCD_LOG_FORMAT: json
    secrets:
      - locd-admin-key
    volumes:
      - locd-data:/var/lib/locd
    ports:
      - "127.0.0.1:50051:50051"           # gRPC (API, grpc.health.v1, reflection)
      - "127.0.0.1:9464:9464"             # HTTP: /metrics
    healthcheck:
      test: ["CMD", "/usr/bin/locctl", "--server", "127.0.0.1:50051", "--timeout", "3", "health"]
      interval: 10s
      timeout: 5s
      start_period: 30s
      retries: 3
    stop_grace_period: 15s                # above --shutdown-grace-ms: SIGTERM, then SIGKILL
    restart: unless-stopped
volumes:
  locd-data: {}
secrets:
  locd-admin-key:
    file: ./locd-admin.key
