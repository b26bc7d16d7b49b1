# swarmsense image: swarm-agent (entry point), swarm-world, swarm-router and swarm in one image.
#
#   docker build -f deploy/Dockerfile --network host -t swarmsense .                # from the repo root
#   docker build -f deploy/Dockerfile --network host --build-arg BASE=swarmsense-base:HASH -t swarmsense .
#
# BASE: any Debian/Ubuntu-like image with python3 (>= 3.11) and python3-venv; by default the
# official python image, or a locally built one where no registry is reachable (see
# docs/deployment.md, "Containers": debootstrap + docker import). pip verifies the index with the
# CA bundle at $PIP_CERT (the base image's /etc/ssl/certs/ca-certificates.crt).
# Configs (scenario, agent config, certificates) are mounted at /config, never baked in.
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}

ARG PIP_INDEX_URL=https://pypi.org/simple
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt \
    PIP_INDEX_URL=${PIP_INDEX_URL} \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_DEFAULT_TIMEOUT=120 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/swarmsense/bin:$PATH \
    ZENOH_RUNTIME="(app: (worker_threads: 1), tx: (worker_threads: 1), rx: (worker_threads: 1))" \
    MPLCONFIGDIR=/tmp/matplotlib

# Dependencies first (a layer that survives code changes), then the project itself.
COPY pyproject.toml /src/pyproject.toml
RUN python3 -m venv /opt/swarmsense \
 && /opt/swarmsense/bin/pip install -q $(python3 -c "import tomllib; print(' '.join(tomllib.load(open('/src/pyproject.toml', 'rb'))['project']['dependencies']))") \
    "setuptools>=77" wheel
COPY README.md /src/README.md
COPY agent /src/agent
COPY world /src/world
COPY bridges /src/bridges
COPY bench /src/bench
RUN /opt/swarmsense/bin/pip install -q --no-deps --no-build-isolation /src \
 && rm -rf /src /root/.cache \
 && useradd --create-home --uid 10001 --shell /usr/sbin/nologin swarm \
 && mkdir -p /ids /out && chown swarm:swarm /ids /out

COPY deploy/entrypoint.sh /opt/swarmsense/entrypoint.sh
USER swarm
WORKDIR /home/swarm
ENTRYPOINT ["/opt/swarmsense/entrypoint.sh"]
CMD ["agent"]
