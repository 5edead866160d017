#!/usr/bin/env bash
# Create .venv (if missing) and install quad_fntsmc with the PyPI ROS 2 Jazzy wheels, pymavlink,
# the test tools and Dask (the cluster extra: --cluster, test/evaluation/test_cluster.py). A
# machine with an apt-installed ROS 2 should instead source it and run `pip install -e .` (no
# `ros` extra) so that it does not get a second rclpy.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[ros,mavlink,test,cluster]"
# compile the numba kernels once (cached under ~/.cache/quad_fntsmc, keyed by the core sources):
# quad-fntsmc sim's and the node graph's (the quick start's flight then only loads them)
.venv/bin/quad-fntsmc warm
