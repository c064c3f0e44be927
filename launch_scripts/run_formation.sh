#!/usr/bin/env bash
# flycam formation run: the world, the recorder and N flying-camera processes, one log each.
#
# Usage: launch_scripts/run_formation.sh [options]      (--name value and --name=value both work)
#   --scenario FILE|lt|st|t1|t2   scenario params YAML or preset (default lt)
#   --trajectory LT|ST|T1|T2|FILE --n N --seed S --camera rendered|projection
#   --heading goal|velocity|hold  --mount locked|follow|rigid  --set name=value (repeatable)
#   --lockstep | --free-running   world waits for every goal and the recorder (default) or runs at 25 Hz
#   --world pybullet|kinematic    which world implementation (default pybullet)
#   --out DIR                     output directory (default runs/<date-time>, a new one per run)
#   --overwrite                   reuse a DIR that is not empty, replacing the run in it
#   --start-timeout SEC           give up if not all processes are matched by then (default 120)
#   --live                        also serve the run to Foxglove while it flies (flycam-live-view,
#                                 ws://localhost:8765; docs/LIVE_VIEW.md)
#   --live-port PORT              the live view's port (default 8765; implies --live)
#
# Writes DIR/scenario.yaml, DIR/bag/ (rosbag2 MCAP), DIR/logs/<process>.log, DIR/judge/ and
# DIR/summary.json (the judge's report of the bag). The scenario is checked before anything is
# written. While the run goes: step k/K, steps/s and the current view ratio (one line updated in
# place on a terminal, a plain line per tenth of the run otherwise). Every child's PID is kept;
# all of them are stopped on exit, also on Ctrl-C or SIGTERM; a bag cut short says so in its
# metadata ("stopped at step k of K", reported by flycam-judge). Exit status: 0 on a complete
# run, 2 on a bad option or scenario, 1 when a process failed, 130 when interrupted.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=env.sh
source "$ROOT/launch_scripts/env.sh"

# the comment block at the top of this file, up to its first line of code
usage() { awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "${BASH_SOURCE[0]}"; }
die() { echo "run_formation: error: $*" >&2; exit 2; }

scenario_args=()
out=""
overwrite=0
mode=""
world_impl="pybullet"
start_timeout=120.0
live=0
live_port=8765
STOP_GRACE_S=15
while [ $# -gt 0 ]; do
  case "$1" in --*=*) set -- "${1%%=*}" "${1#*=}" "${@:2}" ;; esac  # --name=value -> --name value
  case "$1" in
    --scenario|--trajectory|--n|--seed|--camera|--heading|--mount|--set)
      [ $# -ge 2 ] || die "$1 needs a value"; scenario_args+=("$1" "$2"); shift 2 ;;
    --out) [ $# -ge 2 ] || die "--out needs a value"; out="$2"; shift 2 ;;
    --overwrite) overwrite=1; shift ;;
    --lockstep) mode="true"; shift ;;
    --free-running) mode="false"; shift ;;
    --world) [ $# -ge 2 ] || die "--world needs a value"; world_impl="$2"; shift 2 ;;
    --start-timeout) [ $# -ge 2 ] || die "--start-timeout needs a value"; start_timeout="$2"; shift 2 ;;
    --live) live=1; shift ;;
    --live-port) [ $# -ge 2 ] || die "--live-port needs a value"; live=1; live_port="$2"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
[ -n "$mode" ] && scenario_args+=(--set "lockstep=$mode")
case "$world_impl" in
  pybullet|kinematic) ;;
  *) die "--world must be pybullet or kinematic, got $world_impl" ;;
esac
case "$live_port" in
  ''|*[!0-9]*) die "--live-port must be a port number (0..65535), got $live_port" ;;
esac
[ "$live_port" -le 65535 ] || die "--live-port must be a port number (0..65535), got $live_port"

# Validate and resolve the scenario once, before anything is written; every process reads the same file.
params_tmp_dir="$(mktemp -d -t flycam-scenario-XXXXXX)"
params_tmp="$params_tmp_dir/scenario.yaml"
if ! python -m flycam_tools.cli --prog run_formation "${scenario_args[@]}" --out "$params_tmp"; then
  rm -rf "$params_tmp_dir"
  exit 2
fi

# The output directory: a new one, an empty one, or (--overwrite) one whose earlier run is replaced.
# shellcheck source=run_common.sh
source "$ROOT/launch_scripts/run_common.sh"
on_claim_error() { rm -rf "$params_tmp_dir"; }
claim_out_dir "$out" "$overwrite" "" scenario.yaml bag logs judge summary.json
out="$OUT_DIR"
params="$out/scenario.yaml"
mv "$params_tmp" "$params"
rmdir "$params_tmp_dir"
n="$(python -m flycam_tools.cli --scenario "$params" --get n_cameras)"
ros=(--ros-args --params-file "$params" -p use_sim_time:=true)
progress_file="$out/logs/progress.json"

pids=()
names=()
progress_pid=""
stage="run"
stop_progress() {  # end the progress line before anything else is printed
  if [ -n "$progress_pid" ]; then
    kill -TERM "$progress_pid" 2>/dev/null || true
    wait "$progress_pid" 2>/dev/null || true
    progress_pid=""
  fi
}
on_signal() {
  if [ "$stage" = "judge" ]; then exit 130; fi  # the judge says it was interrupted, in one line
  stop_progress
  echo "run_formation: interrupted, stopping ${#pids[@]} processes" >&2
  exit 130
}
cleanup() {
  local status=$?
  trap - EXIT INT TERM
  [ -n "${params_tmp_dir:-}" ] && rm -rf "$params_tmp_dir"
  stop_progress
  stop_children run_formation 10
  if [ "$stage" = "run" ] && [ "$status" -ne 0 ]; then say_bag_status run_formation "$out/bag"; fi
  exit "$status"
}
trap cleanup EXIT
trap on_signal INT TERM


echo "run_formation: N=$n, domain $ROS_DOMAIN_ID, output $out"
start recorder python -m flycam_tools.recorder --out "$out/bag" --progress "$progress_file" "${ros[@]}"
if [ "$live" -eq 1 ]; then
  start live_view python -m flycam_tools.live_view --port "$live_port" "${ros[@]}"
  echo "run_formation: live view: Foxglove -> Open connection -> Foxglove WebSocket -> ws://localhost:$live_port"
fi
for i in $(seq 1 "$n"); do
  start "fc$i" python -m flycam_agent.ros.node "${ros[@]}" -r "__ns:=/fc$i"
done
start world python -m flycam_world.ros.node "${ros[@]}" -p "backend:=$world_impl" -p "start_timeout:=$start_timeout"
world_pid="${pids[-1]}"
python -m flycam_tools.progress --file "$progress_file" --pid "$world_pid" &
progress_pid=$!

# The world exits by itself at the end of the trajectory (or on a failure).
set +e
wait "$world_pid"
world_status=$?
wait "$progress_pid" 2>/dev/null
progress_pid=""
set -e
if [ "$world_status" -ne 0 ]; then
  echo "run_formation: the world exited with status $world_status; see $out/logs/world.log" >&2
  tail -n 5 "$out/logs/world.log" >&2 || true
  exit 1
fi

# Stop recorder and agents (the recorder closes the bag on SIGINT), then judge the bag.
for idx in "${!pids[@]}"; do
  [ "${pids[$idx]}" = "$world_pid" ] || kill -TERM "${pids[$idx]}" 2>/dev/null || true
done
failed=0
for idx in "${!pids[@]}"; do
  [ "${pids[$idx]}" = "$world_pid" ] && continue
  # Fast DDS sometimes hangs in participant destruction at exit (measured: 3 of ~60 runs, after
  # the bag is closed): give each process STOP_GRACE_S, then SIGKILL it.
  deadline=$((SECONDS + STOP_GRACE_S))
  while kill -0 "${pids[$idx]}" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.1; done
  if kill -0 "${pids[$idx]}" 2>/dev/null; then
    echo "run_formation: ${names[$idx]} (pid ${pids[$idx]}) hung at exit after ${STOP_GRACE_S} s: killed" >&2
    kill -KILL "${pids[$idx]}" 2>/dev/null || true
  fi
  set +e
  wait "${pids[$idx]}"
  rc=$?
  set -e
  [ "$rc" -eq 137 ] && grep -q "bag closed" "$out/logs/${names[$idx]}.log" 2>/dev/null && rc=0
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 130 ]; then
    echo "run_formation: ${names[$idx]} exited with status $rc; see $out/logs/${names[$idx]}.log" >&2
    # a flying camera that died is a fault the formation tolerates (the run went on without it);
    # a recorder that failed means the bag cannot be trusted
    [ "${names[$idx]}" = "recorder" ] && failed=1
  fi
done
pids=()
names=()
[ "$failed" -eq 0 ] || exit 1

stage="judge"
python -m flycam_tools.entry judge "$out/bag" --out "$out/judge" --summary "$out/summary.json" | tee "$out/logs/judge.log"
stage="done"
echo "run_formation: bag $out/bag"
echo "run_formation: logs $out/logs"
echo "run_formation: summary $out/summary.json"
