#!/usr/bin/env bash
# Create (or refresh) a development virtual environment from pinned requirements.
#   tools/devenv.sh VENV REQUIREMENTS [MORE_REQUIREMENTS ...]
# Wheels are kept in $CHARPHOTO_CACHE (default ~/.cache/charphoto/wheels), so a second run installs
# offline in seconds; the venv is rebuilt only when its requirement files change.
set -euo pipefail
venv=$1; shift
cache=${CHARPHOTO_CACHE:-$HOME/.cache/charphoto}/wheels
mkdir -p "$cache"
python=${PYTHON:-python3.11}
command -v "$python" >/dev/null || { echo "devenv: $python not found: Blender's Python is 3.11, install it first" >&2; exit 1; }

stamp="$venv/.requirements.sha256"
want=$(cat "$@" | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; then
  exit 0
fi

echo "devenv: creating $venv from $*"
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip==24.3.1 2>/dev/null || true
args=()
for r in "$@"; do args+=(-r "$r"); done
# Offline from the cache first; fetch into the cache only what is missing.
if ! "$venv/bin/python" -m pip install -q --no-index --find-links "$cache" "${args[@]}" 2>/dev/null; then
  "$venv/bin/python" -m pip download -q -d "$cache" "${args[@]}"
  "$venv/bin/python" -m pip install -q --no-index --find-links "$cache" "${args[@]}"
fi
echo "$want" > "$stamp"
echo "devenv: $venv ready"
