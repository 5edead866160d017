#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh || exit 1
status=0
# The Dask tests run in a pytest process of their own: in the full suite's process (after
# test/core) their Ctrl-C test's SIGINT did not reach the client as KeyboardInterrupt on a clean
# clone, and the PX4 emulator's Ctrl-C test after them timed out; alone they pass. Cause not
# found yet (an open defect, see the stop note), so each still runs, and both must pass.
.venv/bin/python -m pytest -q test --ignore=test/evaluation/test_cluster.py || status=$?
.venv/bin/python -m pytest -q test/evaluation/test_cluster.py || status=$?
exit $status
