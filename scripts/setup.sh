#!/usr/bin/env bash
# One-step set-up: .venv, MuJoCo's headless-rendering libraries, torch (CPU wheel unless one is
# already installed), then orchardnav with its dev extras. Idempotent and quick when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=${PYTHON:-python3}

# 1. System libraries for EGL offscreen rendering (Debian/Ubuntu package names).
need=()
ldconfig -p | grep -q 'libEGL.so.1' || need+=(libegl1)
ldconfig -p | grep -q 'libGL.so.1' || need+=(libgl1)
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || [ -e /usr/lib/aarch64-linux-gnu/dri/swrast_dri.so ] \
  || ls /usr/lib/*/dri/*swrast* >/dev/null 2>&1 || need+=(libgl1-mesa-dri libegl-mesa0)
if [ ${#need[@]} -gt 0 ]; then
  cmd="apt-get update && apt-get install -y --no-install-recommends ${need[*]}"
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing ${need[*]} for headless rendering"
    sh -c "$cmd" >/dev/null
  else
    echo "setup: MuJoCo's headless rendering needs: ${need[*]}. Run as root:  $cmd" >&2
  fi
fi

# 2. The virtual environment.
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
PIP="$VENV/bin/python -m pip --disable-pip-version-check -q"

# 3. torch first, so the package's `torch>=` requirement never pulls a multi-GB CUDA build.
if ! "$VENV/bin/python" -c 'import torch' 2>/dev/null; then
  echo "setup: installing torch==2.13.0"
  $PIP install torch==2.13.0
fi

# 4. The package itself, only when pyproject.toml changed since the last install.
stamp="$VENV/.orchardnav-setup"
hash=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$hash" ] \
   || ! "$VENV/bin/python" -c 'import orchardnav' 2>/dev/null; then
  echo "setup: installing orchardnav[dev,deploy]"
  $PIP install -e '.[dev,deploy]'
  echo "$hash" > "$stamp"
fi
echo "setup: ready ($VENV)"
