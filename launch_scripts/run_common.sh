# flycam launch scripts: what run_formation.sh and run_px4.sh share (sourced by both): the output folder
# of a run, the children they start (PID and log kept), stopping them, and the note on a cut bag.
#
# claim_out_dir OUT OVERWRITE PREFIX OUTPUT...
#   OUT: the --out value ("" for the default runs/<PREFIX><date-time>, a new folder for every run: -2,
#   -3, ... when another run took that second; mkdir claims it). OVERWRITE: 1 to reuse a folder that is
#   not empty, whose OUTPUTs (the names a run writes) are removed first; else such a folder is refused.
#   Sets OUT_DIR to the folder, absolute, with logs/ in it. On a problem: `die` (the caller's one-line
#   error and exit 2) after `on_claim_error` (the caller's clean-up, e.g. of a temporary scenario file).

claim_out_dir() {
  local out="$1" overwrite="$2" prefix="$3" name base suffix
  shift 3
  if [ -n "$out" ]; then
    if [ -e "$out" ] && [ ! -d "$out" ]; then on_claim_error; die "--out $out exists and is not a directory"; fi
    if [ -d "$out" ] && [ -n "$(ls -A "$out")" ]; then
      if [ "$overwrite" -ne 1 ]; then
        on_claim_error
        die "--out $out is not empty: choose another --out, or pass --overwrite to replace the run in it"
      fi
      for name in "$@"; do rm -rf "${out:?}/$name"; done
    fi
    mkdir -p "$out" || { on_claim_error; die "cannot create --out $out"; }
  else
    mkdir -p "$ROOT/runs"
    base="$ROOT/runs/$prefix$(date +%Y%m%d-%H%M%S)"
    out="$base"
    suffix=1
    until mkdir "$out" 2>/dev/null; do
      if [ ! -e "$out" ] || [ "$suffix" -ge 1000 ]; then on_claim_error; die "cannot create $out"; fi
      suffix=$((suffix + 1))
      out="$base-$suffix"
    done
  fi
  mkdir -p "$out/logs"
  OUT_DIR="$(cd "$out" && pwd)"
}

# start NAME CMD...: start one child in the background, its output in $out/logs/NAME.log; its PID and
# name are appended to the arrays pids and names.
start() {
  local name="$1"; shift
  "$@" >"$out/logs/$name.log" 2>&1 &
  pids+=("$!")
  names+=("$name")
}

# stop_children PROG SECONDS: SIGTERM every child still in pids, wait up to SECONDS for all of them,
# SIGKILL (and say so) those still there, reap them all.
stop_children() {
  local prog="$1" idx deadline=$((SECONDS + $2))
  for idx in "${!pids[@]}"; do
    kill -TERM "${pids[$idx]}" 2>/dev/null || true
  done
  for idx in "${!pids[@]}"; do
    while kill -0 "${pids[$idx]}" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.1; done
    if kill -0 "${pids[$idx]}" 2>/dev/null; then
      echo "$prog: ${names[$idx]} (pid ${pids[$idx]}) did not stop, killing it" >&2
      kill -KILL "${pids[$idx]}" 2>/dev/null || true
    fi
    wait "${pids[$idx]}" 2>/dev/null || true
  done
}

# say_bag_status PROG BAG: one line with the bag's run status (a run that did not end normally).
say_bag_status() {
  local run_status
  [ -f "$2/metadata.yaml" ] || return 0
  run_status="$(sed -n 's/^ *flycam\.run_status: *//p' "$2/metadata.yaml" | head -n 1)"
  [ -n "$run_status" ] && echo "$1: the bag $2 is marked '$run_status' (flycam-judge reports it)" >&2
  return 0
}
