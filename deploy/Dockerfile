# One image for every stereonav service: `python -m services.<name>` picks the service.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY services ./services
RUN pip install . && useradd --system --uid 10001 stereonav \
    && mkdir -p /cache && chown stereonav /cache
USER stereonav
ENV STEREONAV_CACHE_DIR=/cache
CMD ["python", "-m", "services.gateway"]
