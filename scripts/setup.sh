#!/usr/bin/env bash
# One-step set-up on a fresh machine: system libraries for offscreen OpenGL (EGL on Mesa's software
# driver) and Debian's Chromium (the browser test of `bike8d serve`), a virtual environment in .venv
# with the CPU build of PyTorch, and bike8d with its extras.
# Usage: bash scripts/setup.sh            (idempotent; re-running only checks)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
EGL_PKGS="libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1"
BROWSER_PKGS="chromium"  # driven by Playwright (executable_path); Playwright's own download is not used

missing=""
for p in $EGL_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing system packages:$missing"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: offscreen rendering needs the Debian/Ubuntu packages:$missing" >&2
    echo "setup: install them (sudo apt-get install$missing) and run this again" >&2
    exit 1
  fi
fi

if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing $BROWSER_PKGS (the browser test of bike8d serve)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $BROWSER_PKGS >/dev/null
  else
    echo "setup: WARNING: no Chromium: the browser test of bike8d serve will be SKIPPED." >&2
    echo "setup: install it (sudo apt-get install $BROWSER_PKGS) and run this again to run it" >&2
  fi
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
# The CPU build of torch first, so that the dependency range below installs nothing bigger.
.venv/bin/pip install -q torch==2.13.0 2>&1 | grep -v '^WARNING: Location' || true
.venv/bin/pip install -q -e ".[dev,onnx,sam,serve,browser]" 2>&1 | grep -v '^WARNING: Location' || true
.venv/bin/python -c "import torch, moderngl, fastapi, playwright, bike8d; print('setup: ok, torch', torch.__version__)"
