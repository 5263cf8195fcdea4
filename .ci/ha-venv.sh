#!/usr/bin/env bash
# Home Assistant for the integration test (tests/gateway/api/test_home_assistant.py): a venv of its
# own on Python 3.13 (Home Assistant 2025.x needs it; the gateway runs on 3.11), with every package
# pinned in .ci/ha-requirements.txt. Built once per requirements hash in the user's cache
# (~/.cache/pcc-gateway/ha-<hash>, or PCC_HA_VENV_DIR), and `.venv-ha` in the checkout links to it:
# another clone on the same machine finds it there and pays a hash check; a new machine (CI) builds it
# once: ~110 wheels, ~800 MB installed, 264 s with pip's cache warm and 451 s cold here.
#
# Exit status: 0 when .venv-ha is ready; 1, with one line on stderr saying what is missing (no
# Python 3.13, pip failing), when not. `make test` goes on either way outside CI (the test then
# skips saying `missing: homeassistant ...`); under PCC_REQUIRE it stops.
set -u
cd "$(dirname "$0")/.."
LINK=.venv-ha
REQ=.ci/ha-requirements.txt
want=$(sha256sum "$REQ" | cut -d' ' -f1)
ready() { [ -x "$1/bin/hass" ] && [ "$(cat "$1/.stamp" 2>/dev/null)" = "$want" ]; }
if ready "$LINK"; then
  exit 0
fi
VENV="${PCC_HA_VENV_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/pcc-gateway}/ha-${want:0:12}"
if ready "$VENV"; then
  rm -rf "$LINK" && ln -s "$VENV" "$LINK" && exit 0
fi

find_python() {
  local p
  for p in "${PCC_HA_PYTHON:-}" "$(command -v python3.13 2>/dev/null)" \
           "$(pyenv root 2>/dev/null)"/versions/3.13*/bin/python3.13 "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.13*/bin/python3.13 \
           /root/.pyenv/versions/3.13*/bin/python3.13; do
    if [ -n "$p" ] && [ -x "$p" ] && "$p" -c 'import sys; assert sys.version_info[:2] == (3, 13)' 2>/dev/null; then
      echo "$p"
      return 0
    fi
  done
  return 1
}

PY=$(find_python) || { echo "ha-venv: error: no Python 3.13 (python3.13 on PATH, or pyenv's versions/3.13*; PCC_HA_PYTHON=...)" >&2; exit 1; }
echo "ha-venv: building $VENV with $PY (Home Assistant, pinned in $REQ)"
log=$(mktemp)
start=$(date +%s)
if ! { rm -rf "$VENV" && mkdir -p "$(dirname "$VENV")" && "$PY" -m venv "$VENV" && "$VENV/bin/python" -m pip install --quiet --upgrade pip \
       && "$VENV/bin/python" -m pip install --quiet --no-deps -r "$REQ"; } >"$log" 2>&1; then
  echo "ha-venv: error: installing Home Assistant failed:" >&2
  grep -v "^WARNING: Location" "$log" | tail -n 20 >&2
  rm -f "$log"
  exit 1
fi
rm -f "$log"
echo "$want" > "$VENV/.stamp"
rm -rf "$LINK" && ln -s "$VENV" "$LINK"
echo "ha-venv: ready in $(( $(date +%s) - start )) s ($VENV)"
