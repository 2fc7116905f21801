# One image for every service of the feeding stack; docker/compose.yaml runs them with a Zenoh router.
# Build from the repository root:  docker build -f docker/Dockerfile -t feeding-stack .
# BASE: any Debian-based image with Python 3.11+ and its venv module. Where python:3.11-slim cannot be pulled,
# tests/containers.py builds one from Debian packages (mmdebstrap) and passes --build-arg BASE=feeding-base:bookworm.
ARG BASE=python:3.11-slim
FROM ${BASE}

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    MUJOCO_GL=egl \
    PATH=/opt/venv/bin:$PATH

# EGL for offscreen rendering (feeding render); the C runtimes the wheels link to but do not ship: OpenMP
# (pinocchio_pywrap needs libgomp.so.1, or feeding-ik and feeding-safety fail to import) and quadmath (cmeel's Boost).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libglvnd0 libgomp1 libquadmath0 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 feeding
WORKDIR /opt/feeding
# The pinned dependencies first, in a layer of their own: a change to the code reuses it (seconds, not a minute).
# Into a venv: Debian's own Python refuses system-wide pip installs (PEP 668); python:3.11-slim's does not mind.
COPY docker/constraints.txt ./docker/constraints.txt
RUN python3 -m venv /opt/venv && pip install -r docker/constraints.txt
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
COPY config ./config
# Editable, so config/ stays beside the code where common.config finds it; -c: nothing unpinned slips in.
RUN pip install -c docker/constraints.txt -e . && mkdir -p /opt/feeding/runs && chown feeding /opt/feeding/runs

USER feeding
# Each service is started by its console script, e.g.:  docker run feeding-stack feeding-sim --help
CMD ["feeding", "--help"]
