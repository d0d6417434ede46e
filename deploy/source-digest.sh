#!/usr/bin/env bash
# A digest of what goes into the image (the sources and the build files): `make compose-up`
# rebuilds stereonav:latest when the image's org.stereonav.source label differs from it.
set -euo pipefail
cd "$(dirname "$0")/.."
find pyproject.toml README.md LICENSE deploy/Dockerfile deploy/requirements-runtime.lock shared services \
  -type f \( -name '*.py' -o -name '*.toml' -o -name '*.md' -o -name Dockerfile -o -name '*.lock' \
  -o -name LICENSE \) -print0 \
  | LC_ALL=C sort -z | xargs -0 sha256sum | sha256sum | cut -c1-16
