#!/usr/bin/env bash
# `make image`: build stereonav:latest with no image registry and no package installs in the
# build. Three steps, each timed:
#   1. the base: a Debian bookworm root file system from debootstrap (python3 + venv), imported
#      with `docker import` as $BASE_IMAGE; done once, then kept (the engine keeps the image,
#      build/image/ keeps the tarball for a fresh engine);
#   2. the wheelhouse: `pip wheel` of the exact versions in deploy/requirements-runtime.lock
#      (hashes checked) and of the project, on this host, into build/wheelhouse;
#   3. the image, from deploy/Dockerfile with BASE_IMAGE and WHEELHOUSE as build arguments.
# With a registry, `docker build -f deploy/Dockerfile .` builds the same image from python:3.11-slim.
set -euo pipefail
cd "$(dirname "$0")/.."
BASE_IMAGE=${BASE_IMAGE:-stereonav-base:bookworm}
IMAGE=${IMAGE:-stereonav:latest}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
PYTHON=${PYTHON:-.venv/bin/python}
WORK=build/image
BASE_TAR=$WORK/base-bookworm.tar
WHEELS=build/wheelhouse

step_t0=0
step() { step_t0=$(date +%s%N); echo "==> $*"; }
done_step() { awk -v a="$step_t0" -v b="$(date +%s%N)" 'BEGIN { printf "    done in %.1f s\n", (b - a) / 1e9 }'; }

bash deploy/engine.sh
mkdir -p "$WORK"

if docker image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
  echo "==> base $BASE_IMAGE: present, kept"
else
  if [ ! -s "$BASE_TAR" ]; then
    command -v debootstrap >/dev/null || { echo "debootstrap is not installed (apt-get install debootstrap)" >&2; exit 1; }
    step "base: debootstrap bookworm (python3, python3-venv) from $MIRROR"
    rm -rf "$WORK/rootfs"
    debootstrap --variant=minbase --include=python3,python3-venv bookworm "$WORK/rootfs" "$MIRROR" \
      >"$WORK/debootstrap.log" 2>&1 || { tail -n 20 "$WORK/debootstrap.log" >&2; exit 1; }
    rm -rf "$WORK/rootfs/var/cache/apt/archives/"*.deb "$WORK/rootfs/var/lib/apt/lists/"*
    tar -C "$WORK/rootfs" -cf "$BASE_TAR.tmp" . && mv "$BASE_TAR.tmp" "$BASE_TAR"
    rm -rf "$WORK/rootfs"
    done_step
  fi
  step "base: docker import $BASE_TAR as $BASE_IMAGE"
  docker import "$BASE_TAR" "$BASE_IMAGE" >/dev/null
  done_step
fi

step "wheelhouse: the runtime lock's wheels (hashes checked) and the project's into $WHEELS"
rm -rf "$WHEELS" && mkdir -p "$WHEELS"
{ "$PYTHON" -m pip wheel --quiet --wheel-dir "$WHEELS" --require-hashes --no-deps \
    -r deploy/requirements-runtime.lock \
  && "$PYTHON" -m pip wheel --quiet --wheel-dir "$WHEELS" --no-deps --no-build-isolation .; } \
  >"$WORK/pip-wheel.log" 2>&1 || { tail -n 20 "$WORK/pip-wheel.log" >&2; exit 1; }
echo "    $(ls "$WHEELS" | wc -l) wheels, $(du -sh "$WHEELS" | cut -f1)"
done_step

step "image: docker build $IMAGE from $BASE_IMAGE with the wheelhouse"
# the label lets `make compose-up` tell an image of older sources (deploy/source-digest.sh)
docker build -f deploy/Dockerfile -t "$IMAGE" --build-arg BASE_IMAGE="$BASE_IMAGE" \
  --build-arg WHEELHOUSE="$WHEELS" --label "org.stereonav.source=$(bash deploy/source-digest.sh)" \
  . >"$WORK/docker-build.log" 2>&1 || { tail -n 20 "$WORK/docker-build.log" >&2; exit 1; }
# the image it replaced, now untagged
docker image prune -f --filter "label=org.stereonav.source" >/dev/null
echo "    $(docker image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1/1e6}')"
done_step
