#!/usr/bin/env bash
# The README's main job on the built-in path. The sample photo is rendered by the project itself (the
# test renderer poses the shipped Anny body in a patterned outfit), so no third-party photo is involved;
# then the shipped batch script builds its character: out/sample/ gets the .blend, .glb, preview, report.
set -euo pipefail
cd "$(dirname "$0")/.."
case=${DEMO_CASE:-walking_slim_skirt}
mkdir -p out build/sample
.venv/bin/python tests/fixtures/render_people.py --out build/sample --only "$case" >/dev/null
cp "build/sample/$case/photo.png" out/sample.png
tools/charphoto --input out/sample.png --output out --format blend,glb "$@"
echo "demo: open out/sample/sample.blend in Blender, or look at out/sample/preview.png"
