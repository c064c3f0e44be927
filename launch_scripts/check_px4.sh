#!/usr/bin/env bash
# flycam: is PX4 SITL ready for launch_scripts/run_px4.sh? (`make px4` runs this.)
#
# Usage: launch_scripts/check_px4.sh
#
# Looks where launch_scripts/px4_env.sh looks (FLYCAM_PX4_BUILD, FLYCAM_XRCE_AGENT, FLYCAM_PX4_MSGS; by
# default the git-ignored folder .px4/ of this checkout) and says, one line each, what it found: PX4's
# SITL build (bin/px4 with the SIH airframe 10040_sihsim_quadx), the Micro XRCE-DDS Agent, and px4_msgs
# importable by this venv's rclpy with the messages the bridge uses. flycam does not build PX4: install
# it with PX4's own instructions (docs/PX4.md, "Installing PX4"). Exit status 0 when everything is there,
# 2 otherwise.
set -euo pipefail
if [ "${1:-}" = "-h" ] || [ "${1:-}" = "--help" ]; then
  awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "${BASH_SOURCE[0]}"
  exit 0
fi
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=env.sh
source "$ROOT/launch_scripts/env.sh"
# shellcheck source=px4_env.sh
source "$ROOT/launch_scripts/px4_env.sh"

status=0
ok() { echo "check_px4: ok       $*"; }
missing() { echo "check_px4: MISSING  $*"; status=2; }

if [ -x "$FLYCAM_PX4_BUILD/bin/px4" ]; then
  if compgen -G "$FLYCAM_PX4_BUILD/etc/init.d-posix/airframes/10040_sihsim_quadx" >/dev/null; then
    ok "PX4 SITL build $FLYCAM_PX4_BUILD (SIH quadrotor airframe 10040_sihsim_quadx)"
  else
    missing "PX4 SITL build $FLYCAM_PX4_BUILD has no SIH airframe etc/init.d-posix/airframes/10040_sihsim_quadx"
  fi
else
  missing "PX4 SITL build: no $FLYCAM_PX4_BUILD/bin/px4 (set FLYCAM_PX4_BUILD to a px4_sitl build folder)"
fi
if [ -x "$FLYCAM_XRCE_AGENT" ]; then
  agent_help="$("$FLYCAM_XRCE_AGENT" --help 2>&1 | tr -d '\0' || true)"
  if [[ "$agent_help" == *udp4* ]]; then
    ok "Micro XRCE-DDS Agent $FLYCAM_XRCE_AGENT"
  else
    missing "Micro XRCE-DDS Agent $FLYCAM_XRCE_AGENT does not run (missing libraries? try it by hand)"
  fi
else
  missing "Micro XRCE-DDS Agent: no $FLYCAM_XRCE_AGENT (set FLYCAM_XRCE_AGENT)"
fi
if [ "${FLYCAM_PX4_READY:-0}" = 1 ] || [ -d "$FLYCAM_PX4_MSGS/lib/python3.11/site-packages/px4_msgs" ]; then
  if found="$(PYTHONPATH="$FLYCAM_PX4_MSGS/lib/python3.11/site-packages:${PYTHONPATH:-}" \
      LD_LIBRARY_PATH="$FLYCAM_PX4_MSGS/lib:${LD_LIBRARY_PATH:-}" python -c '
import px4_msgs.msg as m
names = ("VehicleOdometry", "VehicleStatus", "VehicleCommand", "VehicleCommandAck", "VehicleLandDetected",
         "TrajectorySetpoint", "OffboardControlMode")
absent = [n for n in names if not hasattr(m, n)]
print(", ".join(absent) if absent else "")' 2>&1)"; then
    if [ -z "$found" ]; then ok "px4_msgs $FLYCAM_PX4_MSGS"; else missing "px4_msgs $FLYCAM_PX4_MSGS lacks $found"; fi
  else
    missing "px4_msgs $FLYCAM_PX4_MSGS does not import here: $(echo "$found" | tail -n 1)"
  fi
else
  missing "px4_msgs: no $FLYCAM_PX4_MSGS/lib/python3.11/site-packages/px4_msgs (set FLYCAM_PX4_MSGS)"
fi
[ "$status" -eq 0 ] && echo "check_px4: ready: launch_scripts/run_px4.sh and make test-px4 can run"
exit "$status"
