# flycam environment: source this (every launch script, test and CI does).
#   source launch_scripts/env.sh
# Puts the venv, the flycam-* commands and the flycam_msgs build on the paths, keeps DDS on this machine
# (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and picks a ROS_DOMAIN_ID for this run.
# ROS_DOMAIN_ID: kept when already set (so all processes of one run share it); otherwise
# the first id in 0..101 not held by another run on this machine (flock on
# /tmp/flycam-domains/<id>.lock, released when this shell and its children have exited).

_flycam_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export FLYCAM_ROOT="$_flycam_root"
# A fresh checkout has no venv yet: set it up here (setup.sh, idempotent, ~3 min the first time), so the
# flycam-* commands the README names are found right after sourcing this file.
if [ ! -x "$_flycam_root/.venv/bin/flycam-judge" ] && [ -z "${FLYCAM_SETUP_RUNNING:-}" ]; then
  echo "flycam: no set-up venv in $_flycam_root/.venv yet: running launch_scripts/setup.sh" >&2
  FLYCAM_SETUP_RUNNING=1 bash "$_flycam_root/launch_scripts/setup.sh" >&2 \
    || echo "flycam: setup failed (see above); the flycam-* commands are not available" >&2
fi
export VIRTUAL_ENV="$_flycam_root/.venv"
case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac
# The flycam-* commands: ament_python installs console scripts into lib/<package> (the layout
# `ros2 run` and colcon expect), which is not a bin directory; put the tools' and the PX4 bridge's on PATH.
case ":$PATH:" in *":$VIRTUAL_ENV/lib/flycam_tools:"*) ;; *) export PATH="$VIRTUAL_ENV/lib/flycam_tools:$PATH" ;; esac
case ":$PATH:" in *":$VIRTUAL_ENV/lib/flycam_px4:"*) ;; *) export PATH="$VIRTUAL_ENV/lib/flycam_px4:$PATH" ;; esac
_flycam_install="$_flycam_root/install"
_flycam_site="$_flycam_install/lib/python3.11/site-packages"
case ":${PYTHONPATH:-}:" in *":$_flycam_site:"*) ;; *) export PYTHONPATH="$_flycam_site${PYTHONPATH:+:$PYTHONPATH}" ;; esac
case ":${LD_LIBRARY_PATH:-}:" in *":$_flycam_install/lib:"*) ;; *) export LD_LIBRARY_PATH="$_flycam_install/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;; esac
case ":${AMENT_PREFIX_PATH:-}:" in *":$_flycam_install:"*) ;; *) export AMENT_PREFIX_PATH="$_flycam_install:$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;; esac

# Never let DDS discovery leave this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# Fast DDS participant profile: user data over UDPv4 on 127.0.0.1 only, no shared memory (a process
# restarted after a SIGKILL is fed again), more initial announcements (fewer slow discoveries).
# FLYCAM_FASTDDS_PROFILE replaces it (benchmarks/bench_distributed.py --transport shm measures the old one).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FLYCAM_FASTDDS_PROFILE:-$_flycam_root/launch_scripts/fastdds_profile.xml}"
export PYTHONUNBUFFERED=1

if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  # Claim the first id whose lock file nobody holds: flock on an fd of this shell. The lock lives
  # as long as this shell or any process it starts (they inherit the fd), and is released by the
  # kernel when the last of them exits: no stale claims, no race between two shells.
  mkdir -p /tmp/flycam-domains
  for _flycam_id in $(seq 0 101); do
    exec {_flycam_fd}>>"/tmp/flycam-domains/$_flycam_id.lock"
    if flock -n "$_flycam_fd"; then
      export ROS_DOMAIN_ID="$_flycam_id"
      export FLYCAM_DOMAIN_LOCK_FD="$_flycam_fd"
      break
    fi
    exec {_flycam_fd}>&-
  done
  if [ -z "${ROS_DOMAIN_ID:-}" ]; then
    echo "flycam env: no free ROS_DOMAIN_ID in 0..101 (every /tmp/flycam-domains/*.lock is held)" >&2
    return 1 2>/dev/null || exit 1
  fi
fi
unset _flycam_root _flycam_install _flycam_site _flycam_id _flycam_fd
