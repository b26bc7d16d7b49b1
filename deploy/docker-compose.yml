# A swarm in containers on one machine: router, world, N agents, and (profile "dashboard") the
# live dashboard. Every container uses the host's network (loopback endpoints by default).
#
#   swarm agent-config SCENARIO --out deploy/config/agent.toml      # the agents' settings
#   cp SCENARIO.toml deploy/config/scenario.toml                     # the world's scenario
#   docker compose -f deploy/docker-compose.yml up --scale agent=N   # N = swarm.n of the scenario
#   (Debian's docker-compose 1.x: docker-compose -f deploy/docker-compose.yml up --scale agent=N)
#
# Several sites (docs/deployment.md "Several sites"): the core machine runs `router` (and the
# world) with SWARM_LISTEN_HOST=0.0.0.0 (or an address the sites and its own world reach); each site machine runs its own
# router chained to the core, and its agents connect to it:
#   SWARM_CORE=tcp/CORE_IP:7447 docker compose -f deploy/docker-compose.yml --profile sites \
#     up --no-deps --scale agent=K site-router agent   (--no-deps: not the local `router`; the agents
#   retry until their site router is up)
#
# Variables (environment or deploy/.env): SWARM_RUN (run name), SWARM_PORT (router port, 7447),
# SWARM_LISTEN_HOST (the address `router` listens on, 127.0.0.1), SWARM_CORE (the core router a
# site-router chains to), SWARM_CONFIG (host folder mounted at /config), SWARM_OUT (host folder for
# the world's results, writable by uid 10001), SWARM_IMAGE, SWARM_BASE_IMAGE (the Dockerfile's BASE).
version: "2.4"

x-swarm: &swarm
  image: ${SWARM_IMAGE:-swarmsense:latest}
  network_mode: host
  volumes:
    - ${SWARM_CONFIG:-./config}:/config:ro
  environment:
    SWARM_RUN: ${SWARM_RUN:-compose}
    SWARM_CONNECT: tcp/127.0.0.1:${SWARM_PORT:-7447}

services:
  router:
    <<: *swarm
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      network: host
      args:
        BASE: ${SWARM_BASE_IMAGE:-python:3.11-slim-bookworm}
    command: ["swarm-router", "--listen", "tcp/${SWARM_LISTEN_HOST:-127.0.0.1}:${SWARM_PORT:-7447}"]
    healthcheck:
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('${SWARM_LISTEN_HOST:-127.0.0.1}', ${SWARM_PORT:-7447}), 2)"]
      interval: 2s
      timeout: 3s
      retries: 30

  site-router:
    <<: *swarm
    profiles: ["sites"]
    command: ["swarm-router", "--listen", "tcp/127.0.0.1:${SWARM_PORT:-7447}",
              "--connect", "${SWARM_CORE:-tcp/127.0.0.1:7446}"]
    healthcheck:
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('127.0.0.1', ${SWARM_PORT:-7447}), 2)"]
      interval: 2s
      timeout: 3s
      retries: 30

  world:
    <<: *swarm
    depends_on:
      router:
        condition: service_healthy
    volumes:
      - ${SWARM_CONFIG:-./config}:/config:ro
      - ${SWARM_OUT:-./out}:/out
    command: ["swarm-world", "--scenario", "/config/scenario.toml", "--run", "${SWARM_RUN:-compose}",
              "--connect", "tcp/127.0.0.1:${SWARM_PORT:-7447}", "--out", "/out", "--progress"]

  agent:
    <<: *swarm
    depends_on:
      router:
        condition: service_healthy
    volumes:
      - ${SWARM_CONFIG:-./config}:/config:ro
      - ids:/ids
    command: ["agent"]
    restart: on-failure

  dashboard:
    <<: *swarm
    profiles: ["dashboard"]
    depends_on:
      router:
        condition: service_healthy
    command: ["swarm", "dashboard", "--connect", "tcp/127.0.0.1:${SWARM_PORT:-7447}", "--run", "${SWARM_RUN:-compose}",
              "--scenario", "/config/scenario.toml", "--out", "/tmp/dashboard", "--web-port", "9090"]

volumes:
  ids: {}
