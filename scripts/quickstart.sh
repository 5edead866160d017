#!/usr/bin/env bash
# Set up (scripts/setup.sh), then the main job: fly helix_disturbed through the full ROS 2 node
# graph (four processes, lockstep on /clock) and print the tracking figures and the plot path.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
# isolate DDS discovery unless the caller chose a domain
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
.venv/bin/quad-fntsmc launch --scenario helix_disturbed --lockstep --quiet \
  --plot out/helix_disturbed_graph.png
