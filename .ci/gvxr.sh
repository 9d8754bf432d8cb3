#!/usr/bin/env bash
# Optional test extra: gVirtualXray (gvxr) for the simulator cross-check
# (tests/test_simulation_gvxr.py). gvxr renders headless through EGL on Mesa; its bundled
# libraries need these X11/xcb libraries from Debian. Usage: .ci/gvxr.sh [path/to/venv]
set -euo pipefail
VENV="${1:-.venv}"
PACKAGES="libxcb-res0 libxcb-ewmh2 libxcb-composite0 libxcb-xinerama0 libxcb-keysyms1 libxcb-icccm4"
if command -v apt-get >/dev/null 2>&1; then
    SUDO=""
    if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
    # shellcheck disable=SC2086
    if ! dpkg -s $PACKAGES >/dev/null 2>&1; then
        $SUDO apt-get update -qq
        $SUDO apt-get install -y -qq $PACKAGES
    fi
else
    echo "gvxr.sh: no apt-get; install the xcb libraries ($PACKAGES) by hand" >&2
fi
"$VENV/bin/python" -m pip install --quiet "gvxr>=2.0"
"$VENV/bin/python" -c "import gvxrPython3" && echo "gvxr installed"
