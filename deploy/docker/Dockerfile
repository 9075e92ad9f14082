# One image for every PRIOR process; the compose file picks the command.
FROM python:3.11-slim
ENV PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1
WORKDIR /opt/prior
COPY pyproject.toml README.md ./
COPY prior_common ./prior_common
COPY services ./services
COPY prior_cli ./prior_cli
# torch pinned first. Pass --build-arg PIP_INDEX_URL=<your CPU-wheel index> for a small CPU image,
# or leave it for the default wheel (CUDA on x86_64), which a GPU learner wants.
ARG PIP_INDEX_URL
RUN pip install torch==2.13.0 \
 && pip install '.[learner,viewer]'
ENTRYPOINT ["prior"]
