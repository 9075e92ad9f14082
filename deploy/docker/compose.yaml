# The PRIOR system in containers (README, "Run with Docker"):
#
#   deploy/docker/build-offline.sh                     # or: docker compose -f deploy/docker/compose.yaml build
#   docker-compose -p prior -f deploy/docker/compose.yaml up -d --scale sim-server=3
#
# router        the project's own Zenoh router (`prior router`): every other process is its client
# learner       trains the preset (from its shipped policy), checkpoints and TensorBoard logs in the `runs` volume
# sim-server    one batch of envs each; scale with --scale sim-server=N (no container name, no host port)
# viewer        http://localhost:8080
# policy-server the preset's shipped policy on prior/policy/act|info, a router of its own on host port 7448
#
# Variables (environment or an .env file beside this one): PRIOR_PRESET (every service, default
# flat-blind: the preset whose shipped policy walks), PRIOR_ENVS (envs per sim server, 128),
# PRIOR_SIM_THREADS (1), PRIOR_ITERATIONS (the preset's max_iterations), PRIOR_RUN (run folder in the
# volume, compose), PRIOR_CHECKPOINT / PRIOR_POLICY (auto: the preset's shipped policy; none; a name or a
# path such as /runs/compose), PRIOR_PUBLISH_HOST (where the router and policy ports are published,
# 127.0.0.1; 0.0.0.0 for sim servers and robots on other machines, with auth on), PRIOR_VIEWER_PORT (8080),
# PRIOR_POLICY_PORT (7448), PRIOR_ZENOH_CONFIG (a client config in ./zenoh, e.g. /etc/prior/client.json5),
# PRIOR_ZENOH_PROTO (tcp; tls once ./zenoh's configs carry certificates).
#
# Runs with Debian's docker-compose 1.29 (the Compose Specification: no `version:`, depends_on conditions)
# and with `docker compose` v2.

x-common: &common
  init: true  # signals reach the Python processes; `down` stops them at once
  volumes:
    - ./zenoh:/etc/prior:ro
  environment: &environment
    PRIOR_PRESET: ${PRIOR_PRESET:-flat-blind}
    PRIOR_ZENOH_CONNECT: ${PRIOR_ZENOH_PROTO:-tcp}/router:7447
    PRIOR_ZENOH_CONFIG: ${PRIOR_ZENOH_CONFIG:-}
    PRIOR_ZENOH_PROTO: ${PRIOR_ZENOH_PROTO:-tcp}

x-sim-image: &sim-image
  image: prior-locomotion-sim:${PRIOR_IMAGE_TAG:-latest}
  build:
    context: ../..
    dockerfile: deploy/docker/Dockerfile
    target: sim

x-learner-image: &learner-image
  image: prior-locomotion:${PRIOR_IMAGE_TAG:-latest}
  build:
    context: ../..
    dockerfile: deploy/docker/Dockerfile
    target: learner

x-router-healthy: &router-healthy
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    <<: [*common, *sim-image]
    # the project's router rather than zenohd: the same Zenoh version as every client (eclipse-zenoh's
    # wheel), no image to pull, the same --zenoh-config for auth and TLS
    command: ["python", "-m", "prior_common.protocol.router", "--listen",
              "${PRIOR_ZENOH_PROTO:-tcp}/0.0.0.0:7447", "--zenoh-config", "/etc/prior/router.json5"]
    ports:
      - "${PRIOR_PUBLISH_HOST:-127.0.0.1}:${PRIOR_ROUTER_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "prior-docker", "health", "router"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 60s
    restart: unless-stopped

  learner:
    <<: [*common, *learner-image, *router-healthy]
    command: ["prior-docker", "learner", "--connect", "${PRIOR_ZENOH_PROTO:-tcp}/router:7447",
              "--out", "/runs/${PRIOR_RUN:-compose}", "--resume", "--wait-servers", "600"]
    environment:
      <<: *environment
      PRIOR_CHECKPOINT: ${PRIOR_CHECKPOINT:-auto}
      PRIOR_ITERATIONS: ${PRIOR_ITERATIONS:-}
    volumes:
      - ./zenoh:/etc/prior:ro
      - runs:/runs
    healthcheck:
      # one status publication per iteration: healthy while it trains
      test: ["CMD", "prior-docker", "health", "learner", "--timeout", "50"]
      interval: 60s
      timeout: 60s
      retries: 3
      start_period: 600s
    restart: on-failure  # done after PRIOR_ITERATIONS (exit 0); a crash resumes from latest.pt

  sim-server:
    <<: [*common, *sim-image, *router-healthy]
    # `python -m services.sim_server` is `prior sim-server` without the rest of the CLI (which needs torch)
    command: ["python", "-m", "services.sim_server", "--preset", "${PRIOR_PRESET:-flat-blind}",
              "--envs", "${PRIOR_ENVS:-128}", "--threads", "${PRIOR_SIM_THREADS:-1}", "--connect-timeout", "-1"]
    healthcheck:
      test: ["CMD", "prior-docker", "health", "sim"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 120s
    restart: always  # a killed sim server comes back and rejoins the learner

  viewer:
    <<: [*common, *sim-image, *router-healthy]
    # every interface of the container (the viewer's default is 127.0.0.1); the host publishes it on 127.0.0.1 only
    command: ["python", "-m", "services.viewer", "--connect", "${PRIOR_ZENOH_PROTO:-tcp}/router:7447", "--port", "8080",
              "--host", "0.0.0.0"]
    ports:
      - "127.0.0.1:${PRIOR_VIEWER_PORT:-8080}:8080"
    healthcheck:
      test: ["CMD", "prior-docker", "health", "viewer"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 60s
    restart: unless-stopped

  policy-server:
    # on by default: robots and sim2sim clients connect to host port 7448 (PolicyClient) or to the router
    <<: [*common, *learner-image, *router-healthy]
    command: ["prior-docker", "policy-server", "--mode", "router",
              "--listen", "${PRIOR_ZENOH_PROTO:-tcp}/0.0.0.0:7448",
              "--connect", "${PRIOR_ZENOH_PROTO:-tcp}/router:7447"]
    environment:
      <<: *environment
      PRIOR_POLICY: ${PRIOR_POLICY:-auto}
    volumes:
      - ./zenoh:/etc/prior:ro
      - runs:/runs:ro  # PRIOR_POLICY=/runs/compose serves the learner's latest checkpoint
    ports:
      - "${PRIOR_PUBLISH_HOST:-127.0.0.1}:${PRIOR_POLICY_PORT:-7448}:7448"
    healthcheck:
      test: ["CMD", "prior-docker", "health", "policy"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 120s
    restart: unless-stopped

volumes:
  runs:
