#!/usr/bin/env bash
# flycam on PX4 SITL: the unchanged agents fly PX4's own flight stack (SIH), one bridge per vehicle.
#
# Usage: launch_scripts/run_px4.sh [options]      (--name value and --name=value both work)
#   --scenario FILE|lt|st|t1|t2   scenario params YAML or preset (default lt)
#   --trajectory LT|ST|T1|T2|FILE --n N --seed S --camera rendered|projection
#                                 (with a preset: N = 3 and the projection camera unless given, what fits
#                                 PX4 SITL in real time on 2 cores; docs/PX4.md)
#   --heading goal|velocity|hold  --mount locked|follow|rigid  --set name=value (repeatable)
#   --out DIR                     output directory (default runs/px4-<date-time>, a new one per run)
#   --overwrite                   reuse a DIR that is not empty, replacing the run in it
#   --start-timeout SEC           give up if the vehicles are not all at their take-off points,
#                                 and every process matched, by then (default 300)
#   --geofence M                  no setpoint further than M metres from a drone's take-off point (default 1000)
#   --land-timeout SEC            how long to wait for the vehicles to land at the end (default 90)
#   --render-workers W            rendered cameras: render worker processes of the scene (default 0: in the
#                                 scene process; on 2 cores the PX4 instances need the other core)
#   --px4-logs                    keep PX4's own flight logs (ulog, DIR/px4/<i>/log; off by default: ~4 %
#                                 of a core per vehicle)
#
# Starts one Micro XRCE-DDS Agent (UDP on 127.0.0.1), N PX4 SITL instances (px4 -i <i>, SIH, each on the
# ground below its Eq. 11 take-off point), N bridges (flycam-px4-bridge), the scene node (cameras,
# target, proximity readings, ground truth, /clock), the recorder and the N unchanged agents. Always
# free-running (lockstep: false; PX4 runs in real time); the scenario's step_timeout defaults to 0.8 s here
# (a bridge commands a position hold when its agent is silent that long; --set step_timeout=... to change).
# The vehicles take off, the run starts once all hover at their take-off points, they land at its end;
# Ctrl-C lands every vehicle, then stops every process this script started, by PID.
#
# Writes DIR/scenario.yaml, DIR/bag/ (rosbag2 MCAP), DIR/logs/<process>.log, DIR/px4/<i>/ (each PX4
# instance's working folder; with --px4-logs its flight logs under log/), DIR/judge/, DIR/summary.json,
# DIR/logs/cpu.json (CPU per role during the run) and DIR/logs/pids (name and PID of every process it
# started). Needs PX4 (launch_scripts/px4_env.sh says what is missing; docs/PX4.md says how to install
# it). Exit status: 0 on a complete run, 2 on a bad option or scenario or without PX4, 1 when a process
# failed, 130 when interrupted.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=env.sh
source "$ROOT/launch_scripts/env.sh"
# shellcheck source=px4_env.sh
source "$ROOT/launch_scripts/px4_env.sh"

usage() { awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "${BASH_SOURCE[0]}"; }
die() { echo "run_px4: error: $*" >&2; exit 2; }

scenario_args=(--set lockstep=false --set step_timeout=0.8)
out=""
overwrite=0
start_timeout=300.0
geofence=1000.0
land_timeout=90
render_workers=0
px4_log_mode=-1
while [ $# -gt 0 ]; do
  case "$1" in --*=*) set -- "${1%%=*}" "${1#*=}" "${@:2}" ;; esac  # --name=value -> --name value
  case "$1" in
    --scenario|--trajectory|--n|--seed|--camera|--heading|--mount|--set)
      [ $# -ge 2 ] || die "$1 needs a value"; scenario_args+=("$1" "$2"); shift 2 ;;
    --out) [ $# -ge 2 ] || die "--out needs a value"; out="$2"; shift 2 ;;
    --overwrite) overwrite=1; shift ;;
    --start-timeout) [ $# -ge 2 ] || die "--start-timeout needs a value"; start_timeout="$2"; shift 2 ;;
    --geofence) [ $# -ge 2 ] || die "--geofence needs a value"; geofence="$2"; shift 2 ;;
    --land-timeout) [ $# -ge 2 ] || die "--land-timeout needs a value"; land_timeout="$2"; shift 2 ;;
    --render-workers) [ $# -ge 2 ] || die "--render-workers needs a value"; render_workers="$2"; shift 2 ;;
    --px4-logs) px4_log_mode=0; shift ;;
    --lockstep) die "PX4 SITL runs in real time: a PX4 run is always free-running" ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
# a preset (not a scenario file): the size and camera that fit real time on a small machine, unless given
scenario_file=0 n_given=0 camera_given=0
for ((a = 0; a < ${#scenario_args[@]}; a += 2)); do
  case "${scenario_args[$a]}" in
    --scenario) [ -f "${scenario_args[$((a + 1))]}" ] && scenario_file=1 ;;
    --n) n_given=1 ;;
    --camera) camera_given=1 ;;
  esac
done
if [ "$scenario_file" -eq 0 ]; then
  [ "$n_given" -eq 1 ] || scenario_args=(--n 3 "${scenario_args[@]}")
  [ "$camera_given" -eq 1 ] || scenario_args=(--camera projection "${scenario_args[@]}")
fi
[[ "$land_timeout" =~ ^[0-9]+$ ]] || die "--land-timeout must be whole seconds, got $land_timeout"
[[ "$render_workers" =~ ^[0-9]+$ ]] || die "--render-workers must be a whole number >= 0, got $render_workers"
python -c "import sys; v = float(sys.argv[1]); sys.exit(0 if v > 0 else 1)" "$start_timeout" 2>/dev/null \
  || die "--start-timeout must be a number of seconds > 0, got $start_timeout"
python -c "import sys, math; v = float(sys.argv[1]); sys.exit(0 if math.isfinite(v) else 1)" "$geofence" 2>/dev/null \
  || die "--geofence must be a number of metres, got $geofence"

params_tmp_dir="$(mktemp -d -t flycam-scenario-XXXXXX)"
params_tmp="$params_tmp_dir/scenario.yaml"
if ! python -m flycam_tools.cli --prog run_px4 "${scenario_args[@]}" --out "$params_tmp"; then
  rm -rf "$params_tmp_dir"
  exit 2
fi
if [ "$FLYCAM_PX4_READY" != 1 ]; then
  rm -rf "$params_tmp_dir"
  die "PX4 is not installed: $FLYCAM_PX4_MISSING (make px4 says more; docs/PX4.md, 'Installing PX4')"
fi

# shellcheck source=run_common.sh
source "$ROOT/launch_scripts/run_common.sh"
on_claim_error() { rm -rf "$params_tmp_dir"; }
claim_out_dir "$out" "$overwrite" "px4-" scenario.yaml bag logs judge summary.json px4
out="$OUT_DIR"
mkdir -p "$out/px4"
params="$out/scenario.yaml"
mv "$params_tmp" "$params"
rmdir "$params_tmp_dir"
n="$(python -m flycam_tools.cli --scenario "$params" --get n_cameras)"
ros=(--ros-args --params-file "$params" -p use_sim_time:=true)
progress_file="$out/logs/progress.json"
# one XRCE agent port per ROS domain, so two runs on one machine do not share an agent
xrce_port=$((8888 + ROS_DOMAIN_ID))

pids=()
names=()
progress_pid=""
sampler_pid=""
stage="run"
stop_progress() {
  if [ -n "$progress_pid" ]; then
    kill -TERM "$progress_pid" 2>/dev/null || true
    wait "$progress_pid" 2>/dev/null || true
    progress_pid=""
  fi
}
pid_of() { local idx; for idx in "${!names[@]}"; do [ "${names[$idx]}" = "$1" ] && { echo "${pids[$idx]}"; return; }; done; }
alive() { [ -n "$1" ] && kill -0 "$1" 2>/dev/null; }
signal_role() {  # signal_role SIGNAL PREFIX: every child whose name starts with PREFIX
  local idx
  for idx in "${!names[@]}"; do
    case "${names[$idx]}" in "$2"*) kill "-$1" "${pids[$idx]}" 2>/dev/null || true ;; esac
  done
}
wait_role() {  # wait_role PREFIX SECONDS: until every such child has exited (or the time is up)
  local idx deadline=$((SECONDS + $2))
  for idx in "${!names[@]}"; do
    case "${names[$idx]}" in
      "$1"*) while alive "${pids[$idx]}" && [ $SECONDS -lt $deadline ]; do sleep 0.2; done ;;
    esac
  done
}
land_all() {  # every bridge lands its vehicle and exits once it is down
  local airborne=0 idx
  for idx in "${!names[@]}"; do
    case "${names[$idx]}" in bridge*) alive "${pids[$idx]}" && airborne=$((airborne + 1)) ;; esac
  done
  [ "$airborne" -eq 0 ] && return 0
  echo "run_px4: landing $airborne vehicles (up to ${land_timeout} s)" >&2
  signal_role INT bridge
  wait_role bridge "$land_timeout"
}
on_signal() {
  if [ "$stage" = "judge" ]; then exit 130; fi
  stop_progress
  echo "run_px4: interrupted" >&2
  exit 130
}
cleanup() {
  local status=$?
  trap - EXIT INT TERM
  [ -n "${params_tmp_dir:-}" ] && rm -rf "$params_tmp_dir"
  stop_progress
  [ -n "$sampler_pid" ] && kill -TERM "$sampler_pid" 2>/dev/null || true
  # the scene, agents and recorder first (the bag is closed and marked), the vehicles landed by their
  # bridges while PX4 still runs, then PX4 and the XRCE agent
  signal_role TERM scene
  signal_role TERM fc
  signal_role TERM recorder
  land_all
  signal_role TERM px4_
  signal_role TERM xrce
  stop_children run_px4 15
  if [ "$stage" = "run" ] && [ "$status" -ne 0 ]; then say_bag_status run_px4 "$out/bag"; fi
  exit "$status"
}
trap cleanup EXIT
trap on_signal INT TERM

start_in() {  # start_in DIR NAME CMD...: the same, in working folder DIR
  local dir="$1" name="$2"; shift 2
  (cd "$dir" && exec "$@") >"$out/logs/$name.log" 2>&1 &
  pids+=("$!")
  names+=("$name")
}

echo "run_px4: N=$n on PX4 SITL (SIH), domain $ROS_DOMAIN_ID, XRCE agent on 127.0.0.1:$xrce_port, output $out"
# the XRCE agent's DDS participant is made by each PX4 client with UXRCE_DDS_PTCFG=1 (localhost only)
start xrce "$FLYCAM_XRCE_AGENT" udp4 -p "$xrce_port" -v 4
homes="$(python -m flycam_px4.cli homes --scenario "$params")" || die "cannot place the vehicles (see above)"
while read -r i lat lon; do
  mkdir -p "$out/px4/$i"
  start_in "$out/px4/$i" "px4_$i" env PX4_SIM_MODEL=sihsim_quadx PX4_SIMULATOR=sihsim \
    PX4_UXRCE_DDS_PORT="$xrce_port" PX4_PARAM_UXRCE_DDS_PTCFG=1 PX4_PARAM_SDLOG_MODE="$px4_log_mode" \
    PX4_PARAM_SIH_LOC_LAT0="$lat" PX4_PARAM_SIH_LOC_LON0="$lon" \
    "$FLYCAM_PX4_BUILD/bin/px4" -i "$i" -d "$FLYCAM_PX4_BUILD/etc"
done <<<"$homes"
for i in $(seq 1 "$n"); do
  start "bridge$i" python -m flycam_px4.ros.bridge "${ros[@]}" -r "__ns:=/fc$i" -p "geofence_radius:=$geofence"
done
start recorder python -m flycam_tools.recorder --out "$out/bag" --progress "$progress_file" "${ros[@]}"
for i in $(seq 1 "$n"); do
  start "fc$i" python -m flycam_agent.ros.node "${ros[@]}" -r "__ns:=/fc$i"
done
start scene python -m flycam_px4.ros.scene "${ros[@]}" -p "start_timeout:=$start_timeout" \
  -p "render_workers:=$render_workers"
scene_pid="$(pid_of scene)"
for idx in "${!names[@]}"; do echo "${names[$idx]} ${pids[$idx]}"; done >"$out/logs/pids"  # who is who (tests, users)
named=()
for idx in "${!names[@]}"; do
  case "${names[$idx]}" in
    xrce) named+=("xrce/xrce=${pids[$idx]}") ;;
    px4_*) named+=("px4/${names[$idx]}=${pids[$idx]}") ;;
    bridge*) named+=("bridge/${names[$idx]}=${pids[$idx]}") ;;
    fc*) named+=("agent/${names[$idx]}=${pids[$idx]}") ;;
    *) named+=("${names[$idx]}/${names[$idx]}=${pids[$idx]}") ;;
  esac
done
# CPU per role during the run: from the first stored step to (at most a second before) the scene's end
python -m flycam_tools.proc_cpu watch --start-file "$progress_file" --until "$scene_pid" \
  --start "$out/logs/cpu-start.json" --end "$out/logs/cpu-end.json" "${named[@]}" &
sampler_pid=$!
echo "run_px4: waiting for the vehicles to take off and reach their take-off points (logs in $out/logs)"
python -m flycam_tools.progress --file "$progress_file" --pid "$scene_pid" --prefix "run_px4: " &
progress_pid=$!

set +e
wait "$scene_pid"
scene_status=$?
wait "$progress_pid" 2>/dev/null
progress_pid=""
wait "$sampler_pid" 2>/dev/null
sampler_pid=""
set -e
if [ "$scene_status" -ne 0 ]; then
  echo "run_px4: the scene exited with status $scene_status; see $out/logs/scene.log" >&2
  tail -n 5 "$out/logs/scene.log" >&2 || true
  exit 1
fi

# The run is over: the vehicles land by themselves (the bridges see the last step); then everything stops.
echo "run_px4: run complete; the vehicles land"
wait_role bridge "$land_timeout"
land_all
signal_role TERM fc
signal_role TERM recorder
wait_role recorder 15
failed=0
recorder_pid="$(pid_of recorder)"
if alive "$recorder_pid"; then
  kill -KILL "$recorder_pid" 2>/dev/null || true
fi
set +e
wait "$recorder_pid"
rc=$?
set -e
if [ "$rc" -ne 0 ] && [ "$rc" -ne 130 ] && ! { [ "$rc" -eq 137 ] && grep -q "bag closed" "$out/logs/recorder.log"; }; then
  echo "run_px4: the recorder exited with status $rc; see $out/logs/recorder.log" >&2
  failed=1
fi
for idx in "${!names[@]}"; do
  case "${names[$idx]}" in
    bridge*)
      grep -h "bridge of drone" "$out/logs/${names[$idx]}.log" | tail -n 1 | sed 's/^.*\]: /run_px4: /' || true ;;
  esac
done
grep -h "free-running: late goals" "$out/logs/scene.log" | sed 's/^.*\]: /run_px4: scene: /' || true
signal_role TERM px4_
signal_role TERM xrce
wait_role px4_ 15
wait_role xrce 5
for idx in "${!pids[@]}"; do
  alive "${pids[$idx]}" && kill -KILL "${pids[$idx]}" 2>/dev/null
  wait "${pids[$idx]}" 2>/dev/null || true
done
pids=()
names=()
[ "$failed" -eq 0 ] || exit 1

steps="$(python -c 'import json, sys; print(json.load(open(sys.argv[1]))["step"])' "$progress_file" 2>/dev/null \
  || echo 1)"  # the steps stored: what the CPU figures are over
if [ -f "$out/logs/cpu-start.json" ] && [ -f "$out/logs/cpu-end.json" ]; then  # informative: never fails the run
  python -m flycam_tools.proc_cpu report --start "$out/logs/cpu-start.json" --end "$out/logs/cpu-end.json" \
    --steps "$steps" --json "$out/logs/cpu.json" 2>&1 | tee "$out/logs/cpu.log" || true
fi
stage="judge"
python -m flycam_tools.entry judge "$out/bag" --out "$out/judge" --summary "$out/summary.json" | tee "$out/logs/judge.log"
stage="done"
echo "run_px4: bag $out/bag"
echo "run_px4: logs $out/logs$([ "$px4_log_mode" = 0 ] && echo " (PX4 flight logs under $out/px4/<i>/log)")"
echo "run_px4: summary $out/summary.json"
