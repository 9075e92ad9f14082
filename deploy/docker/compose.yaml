# docker compose -f deploy/docker/compose.yaml up --scale sim-server=4
# A router, the learner (trains; its checkpoints land in ./runs), N sim servers and the viewer
# (http://localhost:8080). Every process is a Zenoh client of the router.
version: "3.8"
x-prior: &prior
  build:
    context: ../..
    dockerfile: deploy/docker/Dockerfile
  image: prior-locomotion:latest
  environment:
    PRIOR_ZENOH_CONNECT: tcp/router:7447
  restart: unless-stopped

services:
  router:
    <<: *prior
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      PRIOR_ZENOH_LISTEN: tcp/0.0.0.0:7447
    ports: ["7447:7447"]

  learner:
    <<: *prior
    command: ["learner", "--connect", "tcp/router:7447", "--preset", "${PRIOR_PRESET:-flat-blind}", "--out", "/runs/compose"]
    depends_on: [router]
    volumes: ["../../runs:/runs"]
    restart: "no"

  sim-server:
    <<: *prior
    command: ["sim-server", "--envs", "${PRIOR_ENVS_PER_SERVER:-64}", "--threads", "${PRIOR_THREADS:-2}",
              "--preset", "${PRIOR_PRESET:-flat-blind}"]
    depends_on: [router]
    deploy:
      replicas: 2

  viewer:
    <<: *prior
    command: ["viewer", "--port", "8080"]
    depends_on: [router]
    ports: ["8080:8080"]
