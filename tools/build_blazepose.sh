#!/usr/bin/env bash
# Build assets/blazepose/ (the BlazePose ONNX model + PROVENANCE.json) from the pinned mediapipe wheel.
#   tools/build_blazepose.sh [--check]
# tensorflow-cpu and tf2onnx live only in .venv-blazepose (requirements/tools-blazepose.txt), never in .venv.
# The venv is rebuilt only when its requirement file changes.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=.venv-blazepose
req=requirements/tools-blazepose.txt
python=${PYTHON:-python3.11}
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$req" | cut -d' ' -f1)
if ! { [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; }; then
  echo "build_blazepose: creating $venv from $req (tensorflow-cpu is large: a few minutes)"
  rm -rf "$venv"
  "$python" -m venv "$venv"
  "$venv/bin/python" -m pip install -q -r "$req"
  echo "$want" > "$stamp"
fi
exec "$venv/bin/python" tools/build_blazepose.py "$@"
