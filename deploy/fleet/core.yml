# Multi-host layout, the core host: router, planner, robots (sensor, base), controller and
# gateway, from docker-compose.yml; its router listens for the worker hosts' routers over
# mutual TLS (docs/operations.md, "TLS between routers"). Certificates first, once, on a
# machine of your own (they stay out of git: deploy/fleet/certs/ is ignored):
#   stereonav certs --out deploy/fleet/certs --hosts <core host> --owner-uid 10001
# then copy ca.pem, router.pem and router.key (not ca.key) into deploy/fleet/certs/ on every host.
#   core host:    docker-compose -f docker-compose.yml -f deploy/fleet/core.yml \
#                   up -d --scale recognition=0
#   worker hosts: STEREONAV_CORE_ROUTER=tls/<core host>:7448 \
#                   docker-compose -f deploy/fleet/workers.yml up -d --scale recognition=4
# The routers link into one bus: the controller's pool sees every host's workers. Only the
# TLS port (7448) is published, to the worker hosts: a router without a certificate from
# this CA is refused. This host's services stay on the plain endpoint inside its network.
version: "3.8"

x-tls: &tls
  STEREONAV_ZENOH_TLS_ROOT_CA: /run/secrets/stereonav-tls/ca.pem
  STEREONAV_ZENOH_TLS_CERT: /run/secrets/stereonav-tls/router.pem
  STEREONAV_ZENOH_TLS_KEY: /run/secrets/stereonav-tls/router.key
  STEREONAV_ZENOH_TLS_MTLS: "on"

services:
  zenoh:
    image: stereonav:latest
    command: ["python", "-m", "services.router", "--listen", "tcp/0.0.0.0:7447",
              "--tls-listen", "tls/0.0.0.0:7448"]
    environment:
      <<: *tls
      STEREONAV_INSTANCE: core
    volumes:
      - "${STEREONAV_TLS_DIR:-./deploy/fleet/certs}:/run/secrets/stereonav-tls:ro"
    ports:
      - "${STEREONAV_ROUTER_ADDR:-0.0.0.0}:${STEREONAV_ROUTER_PORT:-7448}:7448"
    healthcheck:
      test: ["CMD-SHELL", "STEREONAV_ZENOH_MODE=client STEREONAV_ZENOH_CONNECT=tcp/127.0.0.1:7447 python -m services.common.healthcheck router"]
      interval: 3s
      timeout: 8s
      retries: 20
