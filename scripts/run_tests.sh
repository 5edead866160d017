#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh || exit 1
status=0
# Two test files run in a pytest process of their own: in the full suite's process (after
# test/core) the Dask Ctrl-C test's SIGINT did not reach the client as KeyboardInterrupt on a
# clean clone, and the PX4 emulator's Ctrl-C test timed out (its child never stopped on SIGINT),
# also with the Dask tests left out; alone they pass. Cause not found yet (an open defect, see
# the stop note); every test still runs, and both runs must pass.
ALONE=(test/evaluation/test_cluster.py test/mavlink/test_px4_emulator.py)
.venv/bin/python -m pytest -q test "${ALONE[@]/#/--ignore=}" || status=$?
.venv/bin/python -m pytest -q "${ALONE[@]}" || status=$?
exit $status
