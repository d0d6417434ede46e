# The whole system on one host: a Zenoh router and one container per service.
#   make compose-up                    (builds the image offline if needed; waits until healthy)
#   docker-compose up -d --scale recognition=3
# No image registry? The router from the project's own image instead of eclipse/zenoh:
#   docker-compose -f docker-compose.yml -f deploy/compose.offline.yml up -d
# Every service is also a plain process: `stereonav up` runs the same set without Docker.
version: "3.8"

x-service: &service
  image: stereonav:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  environment: &env
    STEREONAV_ZENOH_MODE: client
    STEREONAV_ZENOH_CONNECT: tcp/zenoh:7447
    STEREONAV_WORLD_SEED: "${STEREONAV_WORLD_SEED:-0}"
    STEREONAV_PROFILE: "${STEREONAV_PROFILE:-paper}"
    STEREONAV_CLOCK: "${STEREONAV_CLOCK:-lockstep}"
    # images: the sensor renders stereo pairs and the frontend (profile images) makes the
    # scenes from them (docs/stereo-front-end.md)
    STEREONAV_SENSOR: "${STEREONAV_SENSOR:-lines}"
    STEREONAV_LOG_LEVEL: "${STEREONAV_LOG_LEVEL:-INFO}"
    # one BLAS thread per container: the containers are the parallelism
    OPENBLAS_NUM_THREADS: "1"
    OMP_NUM_THREADS: "1"
  depends_on:
    zenoh:
      condition: service_healthy

x-bus-health: &bus-health
  interval: 10s
  timeout: 8s
  retries: 30
  start_period: 120s

services:
  zenoh:
    # pinned to the same version as the eclipse-zenoh Python binding in pyproject.toml
    image: eclipse/zenoh:1.10.0
    command: ["-c", "/etc/zenoh/router.json5"]
    restart: unless-stopped
    volumes:
      - ./deploy/zenoh-router.json5:/etc/zenoh/router.json5:ro
    healthcheck:
      test: ["CMD-SHELL", "wget -q -O- http://127.0.0.1:8000/@/local/router >/dev/null || exit 1"]
      interval: 3s
      timeout: 3s
      retries: 20

  planner:
    <<: *service
    command: ["python", "-m", "services.planner"]
    environment:
      <<: *env
      STEREONAV_MAP_PATH: "${STEREONAV_MAP_PATH:-}"
    volumes:
      - map-cache:/cache
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "planner"]

  sensor:
    <<: *service
    command: ["python", "-m", "services.sensor"]
    environment:
      <<: *env
      STEREONAV_ROBOT_ID: robot-1
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "sensor"]

  base:
    <<: *service
    command: ["python", "-m", "services.base"]
    environment:
      <<: *env
      STEREONAV_ROBOT_ID: robot-1
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "base"]

  recognition:
    # stateless worker: scale with --scale recognition=N (no container name, no host port)
    <<: *service
    command: ["python", "-m", "services.recognition"]
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "recognition"]

  controller:
    <<: *service
    command: ["python", "-m", "services.controller"]
    # the goal store (STEREONAV_STATE_DIR=/state in the image) outlives the container
    volumes:
      - state:/state
    depends_on:
      zenoh:
        condition: service_healthy
      planner:
        condition: service_healthy
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "controller"]

  gateway:
    <<: *service
    command: ["python", "-m", "services.gateway"]
    environment:
      <<: *env
      STEREONAV_HTTP_HOST: 0.0.0.0
      STEREONAV_HTTP_PORT: "8000"
      # the operator token (`make compose-up` keeps one in the state volume)
      STEREONAV_API_TOKEN: "${STEREONAV_API_TOKEN:-}"
      STEREONAV_VIEWER_TOKEN: "${STEREONAV_VIEWER_TOKEN:-}"
    volumes:
      - state:/state
    ports:
      - "${STEREONAV_GATEWAY_ADDR:-0.0.0.0}:${STEREONAV_GATEWAY_PORT:-8000}:8000"
    depends_on:
      zenoh:
        condition: service_healthy
      controller:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=3)"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 60s

  viz:
    # optional (issue #12): `docker compose --profile viz up` adds the live Foxglove view on
    # ws://localhost:8765; STEREONAV_RECORD_PATH=/recordings/run.mcap also records the bus
    # into ./recordings
    <<: *service
    profiles: ["viz"]
    command: ["python", "-m", "services.viz"]
    environment:
      <<: *env
      STEREONAV_FOXGLOVE_HOST: 0.0.0.0
      STEREONAV_FOXGLOVE_PORT: "8765"
      STEREONAV_RECORD_PATH: ${STEREONAV_RECORD_PATH:-}
    ports:
      - "8765:8765"
    volumes:
      - ./recordings:/recordings
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "viz"]

  frontend:
    # sensor mode images (issue #24): `STEREONAV_SENSOR=images docker compose --profile images
    # up` adds robot-1's stereo front end, which answers its captures from stereo frames
    # (STEREONAV_FRAME_SOURCE=bus: a camera's on the bus instead of the simulated renders)
    <<: *service
    profiles: ["images"]
    command: ["python", "-m", "services.frontend"]
    environment:
      <<: *env
      STEREONAV_ROBOT_ID: robot-1
      STEREONAV_FRAME_SOURCE: "${STEREONAV_FRAME_SOURCE:-simulated}"
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "frontend"]

  ros2:
    # optional (issue #28): `docker compose --profile ros2 up` adds the ROS 2 bridge: the
    # robots' topics on rmw_zenoh's keys of ROS_DOMAIN_ID (docs/ros2.md)
    <<: *service
    profiles: ["ros2"]
    command: ["python", "-m", "services.ros2"]
    environment:
      <<: *env
      STEREONAV_ROS_DOMAIN: "${ROS_DOMAIN_ID:-0}"
    healthcheck:
      <<: *bus-health
      test: ["CMD", "python", "-m", "services.common.healthcheck", "ros2"]

volumes:
  map-cache:
  state:
