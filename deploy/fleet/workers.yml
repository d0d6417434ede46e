# Multi-host layout, a worker host: a local router linked to the core host's router over
# mutual TLS, and recognition workers on it (see deploy/fleet/core.yml for the core host and
# the certificates: ca.pem, router.pem and router.key in deploy/fleet/certs/).
#   STEREONAV_CORE_ROUTER=tls/<core host>:7448 \
#     docker-compose -p stereonav-workers -f deploy/fleet/workers.yml up -d --scale recognition=4
# The workers talk to their own router; only the router-to-router link crosses the network,
# TLS both ways (the core checks this router's certificate, this router the core's name), and
# it is re-established by itself when the link or the core router comes back.
version: "3.8"

services:
  zenoh:
    image: stereonav:latest
    restart: unless-stopped
    command: ["python", "-m", "services.router", "--listen", "tcp/0.0.0.0:7447",
              "--connect", "${STEREONAV_CORE_ROUTER:?set STEREONAV_CORE_ROUTER=tls/<core host>:7448}"]
    environment:
      STEREONAV_INSTANCE: workers-router
      STEREONAV_ZENOH_TLS_ROOT_CA: /run/secrets/stereonav-tls/ca.pem
      STEREONAV_ZENOH_TLS_CERT: /run/secrets/stereonav-tls/router.pem
      STEREONAV_ZENOH_TLS_KEY: /run/secrets/stereonav-tls/router.key
      STEREONAV_ZENOH_TLS_MTLS: "on"
    volumes:
      # relative to this file's folder: deploy/fleet/certs
      - "${STEREONAV_TLS_DIR:-./certs}:/run/secrets/stereonav-tls:ro"
    healthcheck:
      test: ["CMD-SHELL", "STEREONAV_ZENOH_MODE=client STEREONAV_ZENOH_CONNECT=tcp/127.0.0.1:7447 python -m services.common.healthcheck router"]
      interval: 3s
      timeout: 8s
      retries: 20

  recognition:
    # stateless worker: --scale recognition=N; instance ids are the container's hostname-pid
    image: stereonav:latest
    restart: unless-stopped
    command: ["python", "-m", "services.recognition"]
    environment:
      STEREONAV_ZENOH_MODE: client
      STEREONAV_ZENOH_CONNECT: tcp/zenoh:7447
      STEREONAV_WORLD_SEED: "${STEREONAV_WORLD_SEED:-0}"
      STEREONAV_PROFILE: "${STEREONAV_PROFILE:-paper}"
      STEREONAV_LOG_LEVEL: "${STEREONAV_LOG_LEVEL:-INFO}"
      OPENBLAS_NUM_THREADS: "1"
      OMP_NUM_THREADS: "1"
    depends_on:
      zenoh:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-m", "services.common.healthcheck", "recognition"]
      interval: 10s
      timeout: 8s
      retries: 30
      start_period: 120s
