#!/usr/bin/env bash
# Create or refresh the project's virtual environment in .venv and install everything the
# project needs: system libraries for headless EGL rendering, the CPU build of PyTorch, then the
# package with its extras. Safe to run again: it only installs what is missing or changed.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON="${PYTHON:-python3}"
VENV="${VENV:-.venv}"
EXTRAS="${EXTRAS:-all,dev,docs}"
TORCH_SPEC="${TORCH_SPEC:-torch==2.13.0}"

# 1. System packages: Mesa's software EGL for MUJOCO_GL=egl, and venv support for Python.
missing=()
if command -v dpkg-query >/dev/null; then
    for pkg in libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgles2; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" \
            || missing+=("$pkg")
    done
    "$PYTHON" -c "import ensurepip" 2>/dev/null || missing+=(python3-venv)
else
    echo "bootstrap: no dpkg here; make sure EGL (Mesa) and Python's venv module are installed" >&2
fi
if ((${#missing[@]})); then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "bootstrap: installing system packages: ${missing[*]}"
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
        echo "bootstrap: installing system packages with sudo: ${missing[*]}"
        sudo -n env DEBIAN_FRONTEND=noninteractive apt-get update -qq
        sudo -n env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
            --no-install-recommends "${missing[@]}"
    else
        echo "bootstrap: missing system packages: ${missing[*]}" >&2
        echo "bootstrap: install them with: sudo apt-get install ${missing[*]}" >&2
        echo "bootstrap: (rendering needs EGL; obs_mode='state' works without it)" >&2
        [[ " ${missing[*]} " == *" python3-venv "* ]] && exit 1
    fi
fi

# 2. Python version.
"$PYTHON" - <<'PY'
import sys
if sys.version_info < (3, 11):
    sys.exit(f"bootstrap: Python >= 3.11 is required, found {sys.version.split()[0]}")
PY

# 3. Virtual environment; torch first (the CPU build on this machine), then the project.
# A venv whose pip is missing (an interrupted or failed creation) is built again.
"$VENV/bin/python" -m pip --version >/dev/null 2>&1 || "$PYTHON" -m venv --clear "$VENV"
stamp="$VENV/.installed"
want="$(cat pyproject.toml scripts/bootstrap.sh scripts/constraints.txt | sha256sum | cut -d' ' -f1)"
want="$want $EXTRAS $TORCH_SPEC"
want="$want $("$VENV/bin/python" -V 2>&1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
echo "bootstrap: setting up $VENV (a few minutes the first time)"
echo "bootstrap: [1/3] upgrading pip"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
echo "bootstrap: [2/3] installing PyTorch's CPU build ($TORCH_SPEC)"
"$VENV/bin/python" -m pip install --quiet "$TORCH_SPEC"
echo "bootstrap: [3/3] installing dpl-aug-env with the extras [$EXTRAS]"
# PYTHONWARNINGS reaches the build backend: it silences setuptools' editable-install banner.
PYTHONWARNINGS=ignore "$VENV/bin/python" -m pip install --quiet -c scripts/constraints.txt \
    -e ".[$EXTRAS]"
echo "$want" > "$stamp"
echo "bootstrap: environment ready in $VENV"
