#!/usr/bin/env bash
# The whole suite: the pure tier once, the Blender tier on Blender 5.0 and on 4.5 LTS.
# Prints each tier's wall time, then one closing line "N passed, N failed, N skipped".
# Fails when any test failed or errored, or when no test ran at all.
set -uo pipefail
cd "$(dirname "$0")/.."
mkdir -p build/test-results
rm -f build/test-results/*.xml
start=$(date +%s)
status=0

run_tier() {  # name venv path...
  local name=$1 venv=$2; shift 2
  local t0=$(date +%s)
  echo "=== $name ($("$venv/bin/python" -c 'import sys; print(sys.version.split()[0])'))"
  "$venv/bin/python" -m pytest "$@" --junitxml="build/test-results/$name.xml" -q
  local rc=$?
  # 5 = no tests collected: that tier is broken, not green
  if [ $rc -ne 0 ]; then status=1; echo "--- $name: pytest exit $rc"; fi
  echo "--- $name: $(( $(date +%s) - t0 )) s"
}

run_tier pure .venv tests/pure ${PYTEST_ARGS:-}
run_tier blender-5.0 .venv tests/blender ${PYTEST_ARGS:-}
run_tier blender-4.5 .venv45 tests/blender ${PYTEST_ARGS:-}

.venv/bin/python - "$status" "$start" <<'PY'
import glob, sys, time
import xml.etree.ElementTree as ET
status, start = int(sys.argv[1]), int(sys.argv[2])
tot = dict(tests=0, failures=0, errors=0, skipped=0)
for f in sorted(glob.glob("build/test-results/*.xml")):
    root = ET.parse(f).getroot()
    for s in ([root] if root.tag == "testsuite" else root.iter("testsuite")):
        for k in tot:
            tot[k] += int(s.get(k, 0))
failed = tot["failures"] + tot["errors"]
passed = tot["tests"] - failed - tot["skipped"]
print(f"suite wall time: {time.time() - start:.0f} s")
print(f"{passed} passed, {failed} failed, {tot['skipped']} skipped")
sys.exit(1 if status or failed or passed == 0 else 0)
PY
