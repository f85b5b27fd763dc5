#!/usr/bin/env bash
# The whole suite, one tier after another:
#   pure-py3.11   tests/pure on .venv   (Python 3.11, numpy 1.26, with the reference packages: oracle tests too)
#   pure-py3.13   tests/pure on .venv53 (Python 3.13, numpy 2; no reference packages there: the oracle-marked
#                 tests are left out and every other test must run, a skip fails)
#   farm          tests/farm on .venv: farm batches on a real one-node Slurm (started and stopped by the tests;
#                 Debian's packages, tools/install_slurm.sh) and the openjd CLI (.venvfarm)
#   blender-4.5   tests/blender on .venv   (bpy 4.5 LTS)
#   blender-5.2   tests/blender on .venv52 (bpy 5.2 LTS)
#   blender-5.3   tests/blender on .venv53 (bpy 5.3)
# Before the Blender tiers the zips for every platform are built once (build/test-dist) for all of them.
# Each tier prints its interpreter, bpy and numpy versions, then its counts and wall time; the closing line
# counts every tier. Fails when any test failed or errored, when a tier's pytest failed (collection errors,
# no tests), or when no test ran at all. PYTEST_ARGS are passed to every tier; TIERS="pure-py3.11 ..." runs
# a subset. CHARPHOTO_T0 (seconds since the epoch, set by `make test`) adds the environment time.
set -uo pipefail
cd "$(dirname "$0")/.."
mkdir -p build/test-results
rm -f build/test-results/*.xml
start=$(date +%s)
status=0
tiers=${TIERS:-pure-py3.11 pure-py3.13 farm blender-4.5 blender-5.2 blender-5.3}

counts() {  # junit xml -> "P passed, F failed, S skipped"
  .venv/bin/python - "$1" <<'PY'
import sys
import xml.etree.ElementTree as ET
try:
    root = ET.parse(sys.argv[1]).getroot()
except (OSError, ET.ParseError):
    print("no results"); sys.exit()
t = dict(tests=0, failures=0, errors=0, skipped=0)
for s in ([root] if root.tag == "testsuite" else root.iter("testsuite")):
    for k in t:
        t[k] += int(s.get(k, 0))
failed = t["failures"] + t["errors"]
print(f"{t['tests'] - failed - t['skipped']} passed, {failed} failed, {t['skipped']} skipped")
PY
}

run_tier() {  # name venv tests [env assignments...]
  local name=$1 venv=$2 tests=$3; shift 3
  local t0=$(date +%s)
  if [ ! -x "$venv/bin/python" ]; then
    echo "=== $name: $venv is missing (run 'make env')"; status=1; return
  fi
  echo "=== $name: $("$venv/bin/python" -c '
import importlib.metadata as md, platform, numpy
try:
    bpy = md.version("bpy")
except md.PackageNotFoundError:
    bpy = "none"
print(f"Python {platform.python_version()}, bpy {bpy}, numpy {numpy.__version__}")')"
  env "$@" "$venv/bin/python" -m pytest "$tests" ${PYTEST_ARGS:-} --junitxml="build/test-results/$name.xml" -q
  local rc=$?
  # 5 = no tests collected: that tier is broken, not green
  if [ $rc -ne 0 ]; then status=1; echo "--- $name: pytest exit $rc"; fi
  echo "--- $name: $(counts "build/test-results/$name.xml") in $(( $(date +%s) - t0 )) s"
}

# The zips every Blender tier installs and validates: built once, as `make package-all` builds them (with
# Blender 4.5's extension tools), so 4.5, 5.2 and 5.3 all install the very same zip.
case " $tiers " in
  *" blender-"*)
    t0=$(date +%s)
    rm -rf build/test-dist
    if .venv/bin/python tools/package.py --platforms linux-x64,windows-x64,macos-arm64 --out build/test-dist; then
      export CHARPHOTO_TEST_ZIPS=$PWD/build/test-dist
    else
      echo "--- package: tools/package.py failed (each tier's test_package.py builds and reports on its own)"
    fi
    echo "--- package: $(( $(date +%s) - t0 )) s"
    ;;
esac

for tier in $tiers; do
  case $tier in
    pure-py3.11) run_tier "$tier" .venv tests/pure ;;
    pure-py3.13) run_tier "$tier" .venv53 tests/pure CHARPHOTO_WITHOUT_ORACLES=1 ;;
    farm) run_tier "$tier" .venv tests/farm ;;
    blender-4.5) run_tier "$tier" .venv tests/blender ;;
    blender-5.2) run_tier "$tier" .venv52 tests/blender ;;
    blender-5.3) run_tier "$tier" .venv53 tests/blender ;;
    *) echo "run_tests: unknown tier '$tier'"; status=1 ;;
  esac
done

.venv/bin/python - "$status" "$start" "${CHARPHOTO_T0:-}" <<'PY'
import glob, sys, time
import xml.etree.ElementTree as ET
status, start, t0 = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
tot = dict(tests=0, failures=0, errors=0, skipped=0)
for f in sorted(glob.glob("build/test-results/*.xml")):
    root = ET.parse(f).getroot()
    for s in ([root] if root.tag == "testsuite" else root.iter("testsuite")):
        for k in tot:
            tot[k] += int(s.get(k, 0))
failed = tot["failures"] + tot["errors"]
passed = tot["tests"] - failed - tot["skipped"]
now = time.time()
envs = f"environments {start - int(t0)} s, " if t0 else ""
print(f"suite wall time: {envs}tests {now - start:.0f} s" + (f", total {now - int(t0):.0f} s" if t0 else ""))
print(f"{passed} passed, {failed} failed, {tot['skipped']} skipped")
sys.exit(1 if status or failed or passed == 0 else 0)
PY
