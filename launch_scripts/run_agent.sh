#!/usr/bin/env bash
# flycam: start ONE flying camera, as a drone's on-board computer would.
#
# Usage: launch_scripts/run_agent.sh --id I [--scenario FILE|lt|st|t1|t2] [--set name=value ...] [--log FILE]
#        (--name value and --name=value both work)
#
# The agent takes its identity from the namespace /fc<I>, reads the scenario params file, and talks
# to whatever honours the topic contract (docs/INTERFACES.md): the simulated world or a real-drone
# bridge. It runs in the foreground until Ctrl-C / SIGTERM, which it passes on to the agent.
# ROS_DOMAIN_ID: set it to the domain of the run to join (env.sh picks a free one otherwise).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=env.sh
source "$ROOT/launch_scripts/env.sh"

die() { echo "run_agent: error: $*" >&2; exit 2; }
# the comment block at the top of this file, up to its first line of code
usage() { awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "${BASH_SOURCE[0]}"; }
id=""
log=""
scenario_args=()
while [ $# -gt 0 ]; do
  case "$1" in --*=*) set -- "${1%%=*}" "${1#*=}" "${@:2}" ;; esac  # --name=value -> --name value
  case "$1" in
    --id) [ $# -ge 2 ] || die "--id needs a value"; id="$2"; shift 2 ;;
    --scenario|--set) [ $# -ge 2 ] || die "$1 needs a value"; scenario_args+=("$1" "$2"); shift 2 ;;
    --log) [ $# -ge 2 ] || die "--log needs a value"; log="$2"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
[[ "$id" =~ ^[1-9][0-9]*$ ]] || die "--id must be a drone id >= 1, got '${id}'"

params="$(mktemp -t "flycam-fc$id-XXXXXX.yaml")"
agent_pid=""
cleanup() {
  trap - EXIT INT TERM
  if [ -n "$agent_pid" ] && kill -0 "$agent_pid" 2>/dev/null; then
    kill -TERM "$agent_pid" 2>/dev/null || true  # TERM: a SIGINT ignored by our parent is ignored by the agent too
    wait "$agent_pid" 2>/dev/null || true
  fi
  rm -f "$params"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

python -m flycam_tools.cli --prog run_agent "${scenario_args[@]}" --out "$params" || exit 2
echo "run_agent: fc$id on ROS_DOMAIN_ID=$ROS_DOMAIN_ID" >&2
if [ -n "$log" ]; then
  python -m flycam_agent.ros.node --ros-args --params-file "$params" -p use_sim_time:=true -r "__ns:=/fc$id" >"$log" 2>&1 &
else
  python -m flycam_agent.ros.node --ros-args --params-file "$params" -p use_sim_time:=true -r "__ns:=/fc$id" &
fi
agent_pid=$!
set +e
wait "$agent_pid"
status=$?
set -e
agent_pid=""
exit "$status"
