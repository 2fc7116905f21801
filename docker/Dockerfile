# One image for every service of the feeding stack; docker/compose.yaml runs them with a Zenoh router.
# Build from the repository root:  docker build -f docker/Dockerfile -t feeding-stack .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    MUJOCO_GL=egl

# EGL for offscreen rendering (feeding render).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libglvnd0 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 feeding
WORKDIR /opt/feeding
COPY docker/constraints.txt ./docker/constraints.txt
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
COPY config ./config
# Pinned by docker/constraints.txt. Editable, so config/ stays beside the code where common.config finds it.
RUN pip install -c docker/constraints.txt -e . && mkdir -p /opt/feeding/runs && chown feeding /opt/feeding/runs

USER feeding
# Each service is started by its console script, e.g.:  docker run feeding-stack feeding-sim --help
CMD ["feeding", "--help"]
