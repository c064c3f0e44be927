# flycam environment: source this (every launch script, test and CI does).
#   source launch_scripts/env.sh
# Puts the venv and the flycam_msgs build on the paths, keeps DDS on this machine
# (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and picks a ROS_DOMAIN_ID for this run.
# ROS_DOMAIN_ID: kept when already set (so all processes of one run share it); otherwise
# the first id in 0..101 not held by another run on this machine (lock files in
# /tmp/flycam-domains, released when the holding shell exits).

_flycam_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export FLYCAM_ROOT="$_flycam_root"
export VIRTUAL_ENV="$_flycam_root/.venv"
case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac
_flycam_install="$_flycam_root/install"
_flycam_site="$_flycam_install/lib/python3.11/site-packages"
case ":${PYTHONPATH:-}:" in *":$_flycam_site:"*) ;; *) export PYTHONPATH="$_flycam_site${PYTHONPATH:+:$PYTHONPATH}" ;; esac
case ":${LD_LIBRARY_PATH:-}:" in *":$_flycam_install/lib:"*) ;; *) export LD_LIBRARY_PATH="$_flycam_install/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;; esac
case ":${AMENT_PREFIX_PATH:-}:" in *":$_flycam_install:"*) ;; *) export AMENT_PREFIX_PATH="$_flycam_install:$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;; esac

# Never let DDS discovery leave this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# Fast DDS participant profile: more initial announcements (fewer slow discoveries).
export FASTRTPS_DEFAULT_PROFILES_FILE="$_flycam_root/launch_scripts/fastdds_profile.xml"
export PYTHONUNBUFFERED=1

if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  # The holder is the shell that sourced this file ($BASHPID: in a subshell $$ would name the
  # long-lived parent and the id would never be released).
  _flycam_me="${BASHPID:-$$}"
  mkdir -p /tmp/flycam-domains
  for _flycam_id in $(seq 0 101); do
    _flycam_lock="/tmp/flycam-domains/$_flycam_id.pid"
    _flycam_holder="$(cat "$_flycam_lock" 2>/dev/null || true)"
    if [ -n "$_flycam_holder" ]; then
      kill -0 "$_flycam_holder" 2>/dev/null && continue
      rm -f "$_flycam_lock"  # its holder is gone
    fi
    # noclobber makes the claim atomic: of two shells racing for an id, one creates the file
    if (set -C; echo "$_flycam_me" >"$_flycam_lock") 2>/dev/null; then
      export ROS_DOMAIN_ID="$_flycam_id"
      break
    fi
  done
  if [ -z "${ROS_DOMAIN_ID:-}" ]; then
    echo "flycam env: no free ROS_DOMAIN_ID in 0..101 (see /tmp/flycam-domains)" >&2
    return 1 2>/dev/null || exit 1
  fi
fi
unset _flycam_root _flycam_install _flycam_site _flycam_id _flycam_lock _flycam_holder _flycam_me
