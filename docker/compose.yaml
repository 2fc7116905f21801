# The feeding stack on one Docker network, in secure mode: a Zenoh router and every service as a client of it,
# each with its own credential (TLS client certificate and password) and the router's access control.
#   .venv/bin/feeding secure-config docker/generated --compose   # fresh secrets; see docs/deployment.md
#   docker build -f docker/Dockerfile -t feeding-stack .
#   docker compose -f docker/compose.yaml up
# Each container mounts only its own folder of docker/generated at /etc/feeding/zenoh (read-only). There is no open
# variant: without the first step the router exits saying to run it (the engine has then made the folders of
# docker/generated itself, Docker as root's: remove them, or generate as root).
# FEEDING_GENERATED (that folder), FEEDING_RUNS (the recordings' folder) and FEEDING_ROUTER_PORT (the router's port
# on the host) move them; tests/integration/test_compose_up.py runs the stack that way, with podman.
name: feeding

x-service: &service
  image: feeding-stack:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  depends_on:
    zenoh:
      condition: service_started
  environment:
    MUJOCO_GL: egl
  init: true
  stop_signal: SIGINT
  stop_grace_period: 10s

services:
  zenoh:
    # The router: `feeding router` (eclipse-zenoh, the same package and version as every service) from the stack's
    # own image, so nothing is pulled from a registry. Runs the generated router.json5: a TLS listener requiring
    # client certificates, the usrpwd dictionary, the per-service access control.
    image: feeding-stack:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    # Every joint state reaches the safety monitor through the router: it takes the sim's priority, as in
    # `feeding demo --router` (SCHED_FIFO 20 where permitted, else nice -5).
    command: ["feeding", "router", "--zenoh-config", "/etc/feeding/zenoh/router.json5", "--realtime-priority", "20"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/router:/etc/feeding/zenoh:ro
    ports:
      - "${FEEDING_ROUTER_PORT:-7447}:7447" # the operator's and observer's way in, from the host
    init: true
    stop_signal: SIGINT
    stop_grace_period: 10s
    restart: unless-stopped
    ulimits:
      nice: 25
      rtprio: 20

  sim:
    <<: *service
    # --require-safety: no motion before the safety monitor's first ok heartbeat (the gate is armed from the start).
    command: ["feeding-sim", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--speed", "1", "--require-safety"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/sim:/etc/feeding/zenoh:ro
    restart: unless-stopped # the sim holds the arm on its own while the safety monitor is gone
    ulimits:
      nice: 25 # RLIMIT_NICE: lets the non-root sim take [sim] nice = -5, as the monitor does
      rtprio: 20 # RLIMIT_RTPRIO: lets it take SCHED_FIFO [sim] realtime_priority = 20, where the host allows
    healthcheck:
      test: ["CMD", "feeding", "health", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--key", "sim/status"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s

  ik:
    <<: *service
    command: ["feeding-ik", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/ik:/etc/feeding/zenoh:ro
    restart: on-failure
    healthcheck:
      test: ["CMD", "feeding", "health", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--query", "ik/fk"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s

  perception:
    <<: *service
    # The camera pipeline's stand-in, on the sim's side of the line: sim/truth/head in, perception/person out.
    command: ["feeding-perception", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/perception:/etc/feeding/zenoh:ro
    restart: unless-stopped # without it the safety monitor holds a spoon near the face (head track lost)
    healthcheck:
      test:
        ["CMD", "feeding", "health", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--key", "perception/person"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s

  safety:
    <<: *service
    command: ["feeding-safety", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/safety:/etc/feeding/zenoh:ro
    restart: always # the monitor must always come back; the sim refuses motion until it is reset
    ulimits:
      nice: 25 # RLIMIT_NICE: lets the non-root monitor take [safety] nice = -5 (20 - 25), ahead of the others
      rtprio: 20 # RLIMIT_RTPRIO: lets it take SCHED_FIFO [safety] realtime_priority = 20, where the host allows
    healthcheck:
      test: ["CMD", "feeding", "health", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--key", "safety/status"]
      interval: 5s
      timeout: 3s
      retries: 2
      start_period: 20s

  planner:
    <<: *service
    # Started and reset from the host with the operator credential (docker/generated/operator).
    command: ["feeding-planner", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/planner:/etc/feeding/zenoh:ro
    depends_on:
      zenoh:
        condition: service_started
      sim:
        condition: service_healthy
      ik:
        condition: service_healthy
      safety:
        condition: service_healthy
    restart: on-failure
    healthcheck:
      test: ["CMD", "feeding", "health", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--key", "planner/status"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s

  recorder:
    <<: *service
    command: ["feeding-recorder", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--output-dir", "/opt/feeding/runs"]
    volumes:
      - ${FEEDING_GENERATED:-./generated}/recorder:/etc/feeding/zenoh:ro
      - ${FEEDING_RUNS:-../runs}:/opt/feeding/runs # writable by uid 1000, the image's user
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "feeding", "health", "--zenoh-config", "/etc/feeding/zenoh/zenoh.json5", "--key", "recorder/status"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
