#!/usr/bin/env bash
# System packages for headless rendering: OpenGL through EGL on Mesa's software rasterizer
# (llvmpipe), no display and no GPU needed. Idempotent: installs only what `dpkg -s` reports
# missing, non-interactively. Debian/Ubuntu only; needs root (or sudo) when something is missing.
#   libegl1          libEGL.so.1, the vendor-neutral EGL loader (glvnd)
#   libgl1           libGL.so.1, which moderngl's EGL backend loads for the GL entry points
#   libegl-mesa0     Mesa's EGL vendor library (surfaceless and device platforms)
#   libgl1-mesa-dri  Mesa's drivers, among them the llvmpipe software rasterizer
# With --browser, also the browser that the web app's end-to-end tests drive (`make test`):
#   chromium         Debian's Chromium (/usr/bin/chromium), run headless by Playwright
set -euo pipefail

PACKAGES=(libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)
WHAT="rendering"
for arg in "$@"; do
  case "$arg" in
    --browser) PACKAGES+=(chromium); WHAT="rendering and browser tests" ;;
    *) echo "install-system-deps.sh: unknown option '$arg' (use --browser)" >&2; exit 2 ;;
  esac
done

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg -s "$p" 2>/dev/null | grep -q '^Status: install ok installed'; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "system packages for $WHAT: all installed (${PACKAGES[*]})"
  exit 0
fi

if ! command -v apt-get >/dev/null; then
  echo "install-system-deps.sh: missing ${missing[*]}, and apt-get is not available; install them with your package manager" >&2
  exit 1
fi

SUDO=()
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null; then SUDO=(sudo); else
    echo "install-system-deps.sh: missing ${missing[*]}; run this script as root" >&2
    exit 1
  fi
fi

echo "installing system packages for $WHAT: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
