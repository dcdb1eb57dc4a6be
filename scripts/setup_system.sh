#!/usr/bin/env bash
# System packages the test suite needs, checked first and installed only when missing:
# - Xvfb and xdotool: the desktop key-source test (a real X server, real key events);
# - Chromium and its driver: the play page's tests (a real browser, headless);
# - the FFmpeg shared libraries torchcodec loads (issue 44): without them LeRobot decodes videos
#   with pyav, and older LeRobot / torchcodec print a 60-line "Could not load libtorchcodec"
#   traceback on every dataset command.
# As root with apt-get (CI, a fresh Debian machine) it installs what is missing; otherwise it prints
# ONE line naming what to install and exits 1. Usage: scripts/setup_system.sh [PYTHON_OF_THE_VENV]
set -euo pipefail
PY="${1:-.venv/bin/python}"

# torchcodec tries FFmpeg 9 down to 4 and loads the first whose libraries are all there; it still
# imports without any, so ask it which one it loaded (LeRobot's own test: ffmpeg_major_version).
# Without the venv yet (a clean clone under .ci/run): libavdevice of FFmpeg 4-8 in the linker cache
# (its package depends on the other libraries torchcodec needs).
torchcodec_loads() {
  if [ -x "$PY" ] && "$PY" -c 'import torchcodec' >/dev/null 2>&1; then
    "$PY" -c 'import sys, torchcodec._core as c; sys.exit(c.ffmpeg_major_version is None)' >/dev/null 2>&1
  else
    ldconfig -p 2>/dev/null | grep -qE 'libavdevice\.so\.(58|59|60|61|62) '
  fi
}

# The FFmpeg libraries of this Debian release (bookworm: FFmpeg 5.1, libavdevice59, which brings
# libavcodec59, libavformat59, libavfilter8, libavutil57; libswscale6 and libswresample4): the
# highest-numbered package apt knows of each, bookworm's names where apt knows none.
ffmpeg_packages() {
  local lib pkg fallback out=()
  for lib in libavdevice:59 libswscale:6 libswresample:4; do
    fallback="${lib%%:*}${lib##*:}"
    lib="${lib%%:*}"
    pkg=$(apt-cache pkgnames "$lib" 2>/dev/null | grep -E "^${lib}[0-9]+$" | sort -V | tail -1 || true)
    out+=("${pkg:-$fallback}")
  done
  echo "${out[@]}"
}

missing=()
for prog in Xvfb:xvfb xdotool:xdotool chromium:chromium chromedriver:chromium-driver; do
  command -v "${prog%%:*}" >/dev/null 2>&1 || missing+=("${prog##*:}")
done
libs=()
torchcodec_loads || read -r -a libs <<<"$(ffmpeg_packages)"
missing+=("${libs[@]}")
[ ${#missing[@]} -eq 0 ] && exit 0

if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  echo "setup_system: installing ${missing[*]}"
  # The programs as .ci/run always installed them (with their recommends: fonts, Mesa for Chromium);
  # the libraries alone (their recommends are hardware video drivers). apt's chatter only on failure.
  progs=("${missing[@]:0:${#missing[@]}-${#libs[@]}}")
  log=$(mktemp)
  if ! {
    apt-get update -qq \
      && { [ ${#progs[@]} -eq 0 ] || DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${progs[@]}"; } \
      && { [ ${#libs[@]} -eq 0 ] || DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${libs[@]}"; }
  } >"$log" 2>&1; then
    tail -5 "$log" >&2
    echo "setup_system: apt-get install ${missing[*]} failed (above)" >&2
    rm -f "$log"
    exit 1
  fi
  rm -f "$log"
  if [ ${#libs[@]} -gt 0 ] && ! torchcodec_loads; then
    echo "setup_system: torchcodec still cannot load FFmpeg after installing ${libs[*]} (it loads FFmpeg 4-9)" >&2
    exit 1
  fi
  exit 0
fi

# Not root, or no apt-get: one line naming what to install.
echo "setup_system: missing system packages (the tests' X server, browser and torchcodec's FFmpeg); as root run: apt-get install ${missing[*]}" >&2
exit 1
