# locd container image (docs/operations.md "Container image").
#
#   podman build --isolation=chroot --format docker -f deploy/Dockerfile -t locd:dev .   # repository root
#   (--format docker keeps the HEALTHCHECK, which the OCI image format has no field for)
#   deploy/container-test.sh                                               # build + smoke test
#
# Stage 1 builds locd, locctl and locd-tenant with the -dev packages; stage 2 is debian:bookworm-slim with
# only the runtime libraries those two binaries load (found by deploy/runtime-packages.sh from
# ldd, so the list cannot drift), a non-root user and the data volume.

FROM debian:bookworm-slim AS build
# The build packages of deploy/install-deps.sh (profile "build": no test, benchmark or fuzz tools).
COPY deploy/install-deps.sh /tmp/install-deps.sh
RUN LOCD_DEPS=build /tmp/install-deps.sh && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY CMakeLists.txt ./
COPY proto proto
COPY core core
COPY server server
COPY clients clients
COPY deploy/runtime-packages.sh deploy/runtime-packages.sh
ARG JOBS=2
RUN cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DLOCD_BUILD_TESTS=OFF -DLOCD_BUILD_BENCHMARKS=OFF \
 && cmake --build build -j"${JOBS}" --target locd locctl locd-tenant \
 && strip build/server/locd build/clients/locctl build/server/locd-tenant \
 && deploy/runtime-packages.sh build/server/locd build/clients/locctl build/server/locd-tenant > build/runtime-packages.txt \
 && cat build/runtime-packages.txt

FROM debian:bookworm-slim
COPY --from=build /src/build/runtime-packages.txt /tmp/runtime-packages.txt
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $(cat /tmp/runtime-packages.txt) \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/* /var/log/apt /var/log/dpkg.log /tmp/runtime-packages.txt
# A fixed non-root uid/gid (10001), so that volume ownership and Kubernetes' runAsUser /
# fsGroup agree with the image.
RUN groupadd --system --gid 10001 locd \
 && useradd --system --uid 10001 --gid 10001 --home-dir /var/lib/locd --no-create-home --shell /usr/sbin/nologin locd \
 && mkdir -p /var/lib/locd && chown 10001:10001 /var/lib/locd
COPY --from=build /src/build/server/locd /src/build/clients/locctl /src/build/server/locd-tenant /usr/bin/
# Configuration is LOCD_* environment variables (every flag has one). The store lives in a
# subdirectory of the volume: a fresh ext4 volume holds lost+found, and locd refuses a
# non-empty directory that is not a locd store. Listening on all interfaces in plaintext needs
# LOCD_ALLOW_PLAINTEXT=true from the operator (a mesh or ingress terminates TLS), or TLS
# (LOCD_TLS_CERT / LOCD_TLS_KEY); the admin key comes from a secret file:
# LOCD_ADMIN_KEY_FILE=/run/secrets/locd-admin-key.
ENV LOCD_LISTEN=0.0.0.0:50051 \
    LOCD_HTTP_LISTEN=0.0.0.0:9464 \
    LOCD_DATA_DIR=/var/lib/locd/data \
    LOCD_LOG_FORMAT=json
VOLUME ["/var/lib/locd"]
WORKDIR /var/lib/locd
USER 10001:10001
EXPOSE 50051 9464
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=3 \
  CMD ["/usr/bin/locctl", "--server", "127.0.0.1:50051", "--timeout", "3", "health"]
# Exec form: locd is PID 1 and receives SIGTERM itself (graceful shutdown, exit 0).
ENTRYPOINT ["/usr/bin/locd"]
