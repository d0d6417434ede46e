# One image for every stereonav service: `python -m services.<name>` picks the service.
#
# The same file builds with a registry and without one:
#   docker build -f deploy/Dockerfile .       python:3.11-slim, the locked dependencies from PyPI
#   make image                                 a debootstrapped Debian base (BASE_IMAGE) and the
#                                              wheels made on the host (WHEELHOUSE): nothing is
#                                              downloaded inside the build
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
# a folder of wheels in the build context; the default one holds none (install from an index)
ARG WHEELHOUSE=deploy/wheelhouse
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
COPY ${WHEELHOUSE} /tmp/wheelhouse
COPY pyproject.toml README.md LICENSE ./
COPY deploy/requirements-runtime.lock ./deploy/
COPY shared ./shared
COPY services ./services
# A virtual environment: Debian's python3 refuses system-wide pip installs (PEP 668), and it
# moves to the final stage whole (the wheels stay behind in this one).
RUN python3 -m venv /opt/stereonav \
    && if ls /tmp/wheelhouse/*.whl >/dev/null 2>&1; then \
         /opt/stereonav/bin/pip install --no-index --find-links /tmp/wheelhouse stereonav; \
       else \
         /opt/stereonav/bin/pip install --require-hashes --no-deps \
           -r deploy/requirements-runtime.lock \
         && /opt/stereonav/bin/pip install --no-deps .; \
       fi

FROM ${BASE_IMAGE}
ENV PYTHONUNBUFFERED=1 PATH=/opt/stereonav/bin:$PATH \
    STEREONAV_CACHE_DIR=/cache STEREONAV_STATE_DIR=/state
COPY --from=build /opt/stereonav /opt/stereonav
RUN useradd --system --uid 10001 stereonav \
    && mkdir -p /cache /state && chown stereonav /cache /state
USER stereonav
WORKDIR /home/stereonav
CMD ["python", "-m", "services.gateway"]
