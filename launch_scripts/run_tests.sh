#!/usr/bin/env bash
# Run the flycam test suite (lint included, as tests) with the workspace environment.
# Usage: launch_scripts/run_tests.sh [pytest args...]
# Exits non-zero when a test fails, and also when no test ran (pytest exit code 5).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=env.sh
source "$ROOT/launch_scripts/env.sh"
# PX4 on the paths when it is installed (the SITL tests in test/px4 run with make test-px4 only)
# shellcheck source=px4_env.sh
source "$ROOT/launch_scripts/px4_env.sh"
cd "$ROOT"
echo "flycam tests: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"
set +e
python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "flycam tests: no test ran (pytest exit code 5): failing" >&2
  exit 1
fi
exit "$rc"
