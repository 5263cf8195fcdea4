# pcc-gateway runtime image: the gateway only (no torch, no training), as a non-root user.
#
#   docker build -f docker/Dockerfile -t pcc-gateway .
#   docker run --rm -p 8000:8000 --device /dev/ttyACM0 ... -e PCC_NODE_URLS=/dev/ttyACM0,... pcc-gateway
#
# Serial devices are passed with --device (compose: `devices:`); the `dialout` group owns them on
# Debian hosts, so the user is in it. State (the SQLite file unless PCC_DB_URL points elsewhere)
# lives in the /data volume.
#
# Build arguments and secrets (both optional; `docker/test.py` uses them on machines without a
# registry or with their own package index):
#   BASE_IMAGE   a Debian bookworm image with Python 3.11 and its venv module (default: the official
#                slim image; docker/make-base.sh makes one from Debian packages)
#   --secret id=pipconf,src=FILE   a pip configuration file used for the install (index URLs,
#                certificates), so that no host name is written into the image or this file
# The image must be built in the Docker format (docker build does; podman/buildah need
# `--format docker`), since OCI images carry no HEALTHCHECK.
ARG BASE_IMAGE=python:3.11-slim-bookworm

FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml setup.py constraints.txt README.md ./
COPY pcc ./pcc
COPY gateway ./gateway
COPY runtime ./runtime
COPY models ./models
COPY firmware_protocol ./firmware_protocol
COPY simulator ./simulator
# runtime dependencies only (no [train], so no torch) plus the PostgreSQL driver; a non-editable
# install, so /src is not needed at run time
RUN --mount=type=secret,id=pipconf,required=false \
    if [ -s /run/secrets/pipconf ]; then export PIP_CONFIG_FILE=/run/secrets/pipconf; fi \
 && python3 -m venv /opt/venv \
 && /opt/venv/bin/pip install --quiet -c constraints.txt ".[postgres]" \
 && /opt/venv/bin/python -c "import pcc.gateway.api.app, onnxruntime, psycopg; import importlib.util as u; assert u.find_spec('torch') is None, 'no torch at run time'"

FROM ${BASE_IMAGE}
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PCC_HOST=0.0.0.0 \
    PCC_PORT=8000 \
    PCC_DATA_DIR=/data \
    PCC_MIGRATIONS_DIR=/app/migrations \
    OMP_NUM_THREADS=1
RUN groupadd --system pcc \
 && useradd --system --gid pcc --groups dialout --home-dir /app --shell /usr/sbin/nologin pcc \
 && mkdir -p /data /app \
 && chown pcc:pcc /data
COPY --from=build /opt/venv /opt/venv
COPY migrations /app/migrations
COPY alembic.ini /app/alembic.ini
COPY models/pretrained /app/models/pretrained
WORKDIR /app
USER pcc
VOLUME ["/data"]
EXPOSE 8000
# healthy = the gateway answers /health and its pipeline runs (a token is sent where one is set)
HEALTHCHECK --interval=15s --timeout=3s --start-period=30s --retries=3 \
  CMD python -c "import json, os, urllib.request as u; t = os.environ.get('PCC_READ_TOKEN') or os.environ.get('PCC_API_TOKEN'); r = u.Request(f'http://127.0.0.1:{os.environ.get(\"PCC_PORT\", \"8000\")}/health', headers={'Authorization': f'Bearer {t}'} if t else {}); h = json.load(u.urlopen(r, timeout=2)); raise SystemExit(0 if h['running'] else 1)"
# PCC_MODEL_DIR (default: the model shipped in the image), PCC_NODE_URLS, PCC_DB_URL, PCC_API_TOKEN
ENV PCC_MODEL_DIR=/app/models/pretrained
ENTRYPOINT ["pcc", "serve"]
CMD []
