#!/usr/bin/env bash
# Build the PRIOR images on a machine whose Docker engine reaches no image registry:
#
#   1. the base image from Debian packages: mmdebstrap (minbase + python3, python3-venv,
#      ca-certificates, from this machine's apt sources) into a tarball, `docker import` of it;
#   2. a wheelhouse built on the host with pip (the versions of .venv, the torch CPU build);
#   3. `docker build` of deploy/docker/Dockerfile's two targets with BASE=that image and the
#      wheelhouse in the context (the Dockerfile then installs with `pip install --no-index`), network off.
#
#   deploy/docker/build-offline.sh            # prior-locomotion-sim:latest and prior-locomotion:latest
#
# Steps already done are skipped (the base image exists, the wheelhouse matches pyproject.toml and
# .venv); FORCE=1 redoes them. Needs root (mmdebstrap, the engine), mmdebstrap and a running engine.
# Environment: PYTHON (the host's Python with pip, default .venv/bin/python), PRIOR_BASE_IMAGE
# (default prior-base:bookworm), PRIOR_IMAGE_TAG (default latest), SUITE (default bookworm),
# PRIOR_DOCKER_WORK (default deploy/docker/.build). Prints one line of timings at the end.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
work=${PRIOR_DOCKER_WORK:-$here/.build}
python=${PYTHON:-$root/.venv/bin/python}
base=${PRIOR_BASE_IMAGE:-prior-base:bookworm}
tag=${PRIOR_IMAGE_TAG:-latest}
suite=${SUITE:-bookworm}
force=${FORCE:-0}
export DOCKER_BUILDKIT=0  # the classic builder: Debian's engine has no buildx, and it needs no registry
mkdir -p "$work"
t0=$(date +%s)
log() { echo "[build-offline] $*" >&2; }

# ---- 1. the base image -------------------------------------------------------------------------
tb=$(date +%s)
if [ "$force" = 1 ] || ! docker image inspect "$base" >/dev/null 2>&1; then
  command -v mmdebstrap >/dev/null || { log "mmdebstrap is missing (apt-get install mmdebstrap)"; exit 1; }
  log "base: mmdebstrap $suite (minbase, python3) -> $base"
  rm -f "$work/base.tar"
  # docs, man pages and locales left out; apt's lists and caches are removed by mmdebstrap's cleanup
  mmdebstrap --quiet --variant=minbase --include=python3,python3-venv,ca-certificates \
    --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
    --dpkgopt='path-exclude=/usr/share/info/*' \
    "$suite" "$work/base.tar"
  docker import --change 'ENV LANG=C.UTF-8' --change 'CMD ["python3"]' --change 'LABEL org.prior-locomotion.build-offline=1' \
    --message "Debian $suite minbase + python3 (mmdebstrap)" "$work/base.tar" "$base" >/dev/null
  rm -f "$work/base.tar"
fi
base_s=$(( $(date +%s) - tb ))

# ---- 2. the wheelhouse -------------------------------------------------------------------------
tw=$(date +%s)
"$python" -m pip --version >/dev/null || { log "$python has no pip (make venv first)"; exit 1; }
# the versions of the host's environment (the one the tests ran with), the project itself left out
"$python" -m pip freeze --exclude-editable | grep -viE '^(prior-locomotion|-e |#)' > "$work/constraints.new"
stamp=$(cat "$root/pyproject.toml" "$work/constraints.new" | sha256sum | cut -c1-16)
if [ "$force" = 1 ] || [ "$(cat "$work/wheels/.stamp" 2>/dev/null)" != "$stamp" ]; then
  log "wheelhouse: pip wheel '.[learner,viewer]' -> $work/wheels"
  rm -rf "$work/wheels"
  mkdir -p "$work/wheels"
  mv "$work/constraints.new" "$work/constraints.txt"
  if ! (cd "$root" && "$python" -m pip wheel --wheel-dir "$work/wheels" --constraint "$work/constraints.txt" \
      'setuptools>=68' wheel '.[learner,viewer]') > "$work/wheelhouse.log" 2>&1; then
    tail -40 "$work/wheelhouse.log" >&2
    log "pip wheel failed (all of it: $work/wheelhouse.log)"
    exit 1
  fi
  rm -f "$work/wheels"/prior_locomotion-*.whl  # the image builds the package from the sources
  echo "$stamp" > "$work/wheels/.stamp"
else
  rm -f "$work/constraints.new"
fi
wheels_s=$(( $(date +%s) - tw ))

# ---- 3. the images -----------------------------------------------------------------------------
# The build context, one snapshot for both targets (so they share the build stage even while the tree
# changes): the package sources (tracked and untracked, no caches), the Dockerfile and its helper, the
# wheelhouse as wheels/; nothing else of the host goes in.
tar -C "$root" --exclude='__pycache__' --exclude='*.pyc' --exclude='*.egg-info' -cf "$work/context.tar" \
  pyproject.toml prior_common services prior_cli deploy/docker/Dockerfile deploy/docker/prior_docker.py \
  -C "$work" wheels
ti=$(date +%s)
# The build stage is tagged too (prior-locomotion-build): the cache of the next build. Every image made
# here carries the label below, so the versions that a new build replaced (untagged now) are removed
# afterwards, and no other image of the engine: with vfs each of them holds gigabytes.
label=org.prior-locomotion.build-offline=1
for target in build sim learner; do
  case $target in build) name=prior-locomotion-build ;; sim) name=prior-locomotion-sim ;; *) name=prior-locomotion ;; esac
  log "image: $name:$tag (target $target, base $base)"
  if ! docker build --network none --target "$target" -f deploy/docker/Dockerfile --build-arg BASE="$base" \
      --label "$label" -t "$name:$tag" - < "$work/context.tar" > "$work/build-$target.log" 2>&1; then
    tail -40 "$work/build-$target.log" >&2
    log "docker build of $target failed (all of it: $work/build-$target.log)"
    exit 1
  fi
done
rm -f "$work/context.tar"
docker image prune --force --filter "label=$label" >/dev/null
images_s=$(( $(date +%s) - ti ))

size() { docker image inspect --format '{{.Size}}' "$1" | awk '{printf "%.0f", $1 / 1e6}'; }
printf '{"base_image": "%s", "base_mb": %s, "sim_image_mb": %s, "learner_image_mb": %s, '\
'"base_s": %d, "wheelhouse_s": %d, "images_s": %d, "total_s": %d}\n' \
  "$base" "$(size "$base")" "$(size "prior-locomotion-sim:$tag")" "$(size "prior-locomotion:$tag")" \
  "$base_s" "$wheels_s" "$images_s" "$(( $(date +%s) - t0 ))"
