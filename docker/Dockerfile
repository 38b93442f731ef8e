# One image for every node of the testbed: the scheduler, the driver, the six ECUs, the
# plant, the bus monitor and the logger differ only in their command (docker/compose.yaml).
# Build from the repository root: docker build -f docker/Dockerfile -t rbs-testbed .
# The base is pinned to a patch release; pin its digest too (FROM ...@sha256:...) for
# bit-for-bit rebuilds.
ARG PYTHON=python:3.11.13-slim-bookworm

# -- build: a C compiler for the plant FMU, the project installed into a venv ----------------
FROM ${PYTHON} AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
ENV RBS_CACHE_DIR=/opt/rbs/cache \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg
WORKDIR /opt/rbs
COPY pyproject.toml README.md ./
COPY cosim cosim
COPY dbc dbc
COPY diagnosis diagnosis
COPY ecus ecus
COPY faults faults
COPY plant plant
COPY scenarios scenarios
COPY studies studies
# The README's install on a bare machine, as written there: install, then a one-second
# check run that builds the plant FMU from its C sources and learns the bus monitor's
# thresholds, both into the cache copied below.
RUN python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/rbs run --duration 1 --monitor
# Vector SIL Kit into the same cache, for docker/compose.silkit.yaml
RUN .venv/bin/rbs silkit install

# -- run: the venv and the cache, no compiler ------------------------------------------------
FROM ${PYTHON}
# iproute2 for the vcan service (docker/setup-vcan.sh); nothing else is added
RUN apt-get update \
    && apt-get install -y --no-install-recommends iproute2 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --uid 1000 --user-group --create-home rbs \
    && install -d -o rbs -g rbs /srv/rbs /srv/rbs/runs
COPY --from=build /opt/rbs/.venv /opt/rbs/.venv
# the nodes run as rbs: what the cache lacks (another scenario's thresholds) they add
COPY --from=build --chown=rbs:rbs /opt/rbs/cache /opt/rbs/cache
COPY dbc /srv/rbs/dbc
COPY docker/setup-vcan.sh /usr/local/bin/setup-vcan
ENV PATH=/opt/rbs/.venv/bin:$PATH \
    RBS_CACHE_DIR=/opt/rbs/cache \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib
WORKDIR /srv/rbs
USER rbs
CMD ["rbs", "--help"]
