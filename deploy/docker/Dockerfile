# The PRIOR images, two targets of one file (build context: the repository root):
#
#   sim      router, sim servers, viewer: no torch (a sim server never imports it)
#   learner  learner and policy server (and every other `prior` command): torch (CPU), rsl-rl, TensorBoard, ONNX
#
# Anywhere with a registry, the ordinary way (BuildKit reads Dockerfile.dockerignore beside this file):
#   docker build -f deploy/docker/Dockerfile --target sim     -t prior-locomotion-sim .
#   docker build -f deploy/docker/Dockerfile --target learner -t prior-locomotion .
# Without a registry: deploy/docker/build-offline.sh (a Debian base made with mmdebstrap, a wheelhouse
# from the host's pip in the context as wheels/, installed here with `pip install --no-index`).
#
# Each image is its base plus one layer (the virtual environment /opt/prior, the shipped policies inside
# it as package data) and an empty /runs owned by the unprivileged user. Metadata comes before the big
# layer and is the same in both targets: with a copying storage driver (vfs) every step copies the
# whole file system, so steps on top of the big layer are what makes a build slow.
ARG BASE=python:3.11-slim

FROM ${BASE} AS build
# where torch comes from on an ordinary build: the CPU wheels (a plain `pip install torch` on x86_64
# pulls the multi-GB CUDA build; --build-arg TORCH_INDEX_URL=https://pypi.org/simple for that one)
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
COPY . /ctx
# The sim environment first (the package with the viewer extra, no torch), kept as /stage/sim; then
# torch and the learner extra into the same /opt/prior (scripts there name /opt/prior/bin/python).
RUN set -eu; \
    if [ -d /ctx/wheels ]; then export PIP_NO_INDEX=1 PIP_FIND_LINKS=/ctx/wheels; fi; \
    export PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore; \
    python3 -m venv /opt/prior; \
    /opt/prior/bin/pip install --quiet "/ctx[viewer]"; \
    install -m 0755 /ctx/deploy/docker/prior_docker.py /opt/prior/bin/prior-docker; \
    mkdir -p /stage /runs; \
    cp -a /opt/prior /stage/sim; \
    /opt/prior/bin/pip install --quiet --extra-index-url "$TORCH_INDEX_URL" torch==2.13.0; \
    /opt/prior/bin/pip install --quiet "/ctx[learner,viewer]"

FROM ${BASE} AS sim
ENV PATH=/opt/prior/bin:$PATH PYTHONUNBUFFERED=1 HOME=/tmp MPLCONFIGDIR=/tmp/matplotlib
USER 10001:10001
COPY --from=build --chown=10001:10001 /runs /runs
WORKDIR /runs
COPY --from=build /stage/sim /opt/prior

FROM ${BASE} AS learner
ENV PATH=/opt/prior/bin:$PATH PYTHONUNBUFFERED=1 HOME=/tmp MPLCONFIGDIR=/tmp/matplotlib
USER 10001:10001
COPY --from=build --chown=10001:10001 /runs /runs
WORKDIR /runs
COPY --from=build /opt/prior /opt/prior
