# flycam: run_stage, the progress display of launch_scripts/setup.sh (sourced; bash).
#
#   run_stage LABEL LOG CMD [ARG...]
#
# Runs CMD (a command or a shell function) with its output in LOG and shows that it is working:
# on a terminal, one line updated in place every STAGE_POLL_S with the seconds elapsed and the
# last line of LOG (e.g. pip's "Collecting numpy", make's "[ 45%] Building ..."); otherwise
# (a log, a pipe) a plain line when it starts, one every STAGE_LOG_EVERY_S while it runs, and one
# when it is done. Returns CMD's exit status. Ctrl-C or SIGTERM stops CMD too.
STAGE_PREFIX="${STAGE_PREFIX:-flycam setup: }"
STAGE_POLL_S="${STAGE_POLL_S:-0.5}"
STAGE_LOG_EVERY_S="${STAGE_LOG_EVERY_S:-10}"
STAGE_WIDTH=60  # characters of the log's last line shown

_stage_last_line() { tail -n 1 "$1" 2>/dev/null | tr -d '\r' | sed 's/^[[:space:]]*//' | cut -c "1-$STAGE_WIDTH"; }

run_stage() {
  local label="$1" log="$2"
  shift 2
  local start=$SECONDS rc=0 tty=0 next_log=$STAGE_LOG_EVERY_S
  local cols=80
  if [ -t 1 ]; then
    tty=1
    cols="$(tput cols 2>/dev/null || echo 80)"
  fi
  [ "$tty" -eq 1 ] || echo "${STAGE_PREFIX}${label} ..."
  "$@" >"$log" 2>&1 &
  local pid=$!
  # shellcheck disable=SC2064  # the PID is meant to be fixed now
  trap "kill -TERM $pid 2>/dev/null; wait $pid 2>/dev/null; echo; echo '${STAGE_PREFIX}interrupted' >&2; exit 130" INT TERM
  while kill -0 "$pid" 2>/dev/null; do
    local elapsed=$((SECONDS - start))
    if [ "$tty" -eq 1 ]; then
      local line="${STAGE_PREFIX}[${elapsed} s] ${label}: $(_stage_last_line "$log")"
      printf '\r%s\033[K' "${line:0:$((cols - 1))}"  # never wider than the terminal: \r must reach its start
    elif [ "$elapsed" -ge "$next_log" ]; then
      echo "${STAGE_PREFIX}${label}: ${elapsed} s, $(_stage_last_line "$log")"
      next_log=$((next_log + STAGE_LOG_EVERY_S))
    fi
    sleep "$STAGE_POLL_S"
  done
  wait "$pid" || rc=$?
  trap - INT TERM
  [ "$tty" -eq 1 ] && printf '\r\033[K'
  if [ "$rc" -eq 0 ]; then
    echo "${STAGE_PREFIX}${label}: done in $((SECONDS - start)) s"
  fi
  return "$rc"
}
