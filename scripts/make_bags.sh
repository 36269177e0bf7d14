#!/usr/bin/env bash
# Regenerates the example recordings in bags/ (run after scripts/setup.sh):
#   bash scripts/make_bags.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42} ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
for scenario in moscow_stable equatorial_fig2_4 gyrocompass_equator_17h; do
  rm -rf "bags/$scenario"
  .venv/bin/gyro_stack --scenario "$scenario" -o "bags/$scenario" --no-plot --quiet
done
du -sh bags/*
