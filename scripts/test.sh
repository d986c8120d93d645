#!/usr/bin/env bash
# Install everything the tests need and run the whole suite (slow tests included).
# Idempotent: a second run installs nothing new. Meant for Debian, as root (CI, the
# dev machine); elsewhere install Chromium yourself and run the last two steps.
#
# Python: the active virtual environment if there is one, else .venv in the checkout,
# created with ${PYTHON:-python3} (so Debian's externally managed python3, PEP 668,
# works as well as pyenv's). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."

# Headless Chromium for the browser tests (Playwright drives the system build).
if [ ! -x /usr/bin/chromium ]; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "test.sh: installing chromium (apt-get)"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq
        apt-get install -y -qq chromium >/dev/null
    else
        echo "test.sh: /usr/bin/chromium missing and not root on Debian: browser tests may fail" >&2
    fi
fi

if [ -n "${VIRTUAL_ENV:-}" ]; then
    VENV="$VIRTUAL_ENV"
else
    VENV="$PWD/.venv"
    if [ ! -x "$VENV/bin/python" ]; then
        echo "test.sh: creating $VENV with ${PYTHON:-python3}"
        "${PYTHON:-python3}" -m venv "$VENV"
    fi
fi
export PATH="$VENV/bin:$PATH"
PY="$VENV/bin/python"

echo "test.sh: pip install -e '.[test,cluster]' into $VENV"
"$PY" -m pip install --quiet --disable-pip-version-check -e '.[test,cluster]'

echo "test.sh: python -m pytest"
set +e
"$PY" -m pytest "$@"
status=$?
set -e
if [ "$status" -eq 5 ]; then
    echo "test.sh: pytest collected no tests: failing" >&2
    exit 1
fi
exit "$status"
