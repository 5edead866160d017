#!/usr/bin/env bash
# Run a test selection N times in a row and count the failed runs (a test that fails now and
# then is a defect). Usage: scripts/repeat_tests.sh [N] [pytest arguments...]; default: 20 runs
# of the tests that start nodes or the launcher. The MAVLink SITL tests join in when
# ARDUPILOT_SITL names the binary. Needs the venv of scripts/setup.sh.
set -uo pipefail
cd "$(dirname "$0")/.."
n=${1:-20}
shift || true
if [ "$#" -eq 0 ]; then
  set -- test/nodes test/test_launcher.py test/test_recording_crash.py
fi
log=$(mktemp -d)
failed=0
for i in $(seq 1 "$n"); do
  if .venv/bin/python -m pytest -q -p no:cacheprovider "$@" > "$log/run_$i.txt" 2>&1; then
    echo "run $i/$n: $(tail -1 "$log/run_$i.txt")"
  else
    failed=$((failed + 1))
    echo "run $i/$n FAILED: $(grep -E '^FAILED|^ERROR' "$log/run_$i.txt" | head -3 | tr '\n' ' ')"
  fi
done
echo "$failed of $n runs failed (logs in $log)"
[ "$failed" -eq 0 ]
