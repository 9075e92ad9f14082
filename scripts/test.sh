#!/usr/bin/env bash
# The test suite, with what it needs from the system: Debian's chromium for the viewer test.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
      || echo "warning: could not install chromium; the browser test will be skipped" >&2
  fi
fi
exec .venv/bin/python -m pytest -q -p no:cacheprovider --durations=15 "$@"
