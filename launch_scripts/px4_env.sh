# flycam PX4 environment: source after env.sh (run_px4.sh and the SITL tests do).
#   source launch_scripts/px4_env.sh
# Finds a PX4 SITL build, the Micro XRCE-DDS Agent and the px4_msgs build, and puts them on the paths.
# Where they are (defaults: the folder .px4/ of the checkout, docs/PX4.md "Installing PX4"):
#   FLYCAM_PX4_BUILD   PX4's SITL build folder, with bin/px4 and etc/      (default .px4/px4-build)
#   FLYCAM_XRCE_AGENT  the MicroXRCEAgent executable                      (default .px4/xrce/bin/MicroXRCEAgent)
#   FLYCAM_PX4_MSGS    the px4_msgs install prefix (lib/, lib/python3.11)  (default .px4/px4_msgs-install)
# Sets FLYCAM_PX4_READY=1 when all three are there, else FLYCAM_PX4_MISSING (one line: what is missing).

_flycam_px4_root="${FLYCAM_ROOT:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)}"
export FLYCAM_PX4_BUILD="${FLYCAM_PX4_BUILD:-$_flycam_px4_root/.px4/px4-build}"
export FLYCAM_XRCE_AGENT="${FLYCAM_XRCE_AGENT:-$_flycam_px4_root/.px4/xrce/bin/MicroXRCEAgent}"
export FLYCAM_PX4_MSGS="${FLYCAM_PX4_MSGS:-$_flycam_px4_root/.px4/px4_msgs-install}"
_flycam_px4_missing=()
[ -x "$FLYCAM_PX4_BUILD/bin/px4" ] && [ -d "$FLYCAM_PX4_BUILD/etc" ] \
  || _flycam_px4_missing+=("PX4 SITL build (no $FLYCAM_PX4_BUILD/bin/px4; set FLYCAM_PX4_BUILD)")
[ -x "$FLYCAM_XRCE_AGENT" ] || _flycam_px4_missing+=("Micro XRCE-DDS Agent (no $FLYCAM_XRCE_AGENT; set FLYCAM_XRCE_AGENT)")
_flycam_px4_site="$FLYCAM_PX4_MSGS/lib/python3.11/site-packages"
[ -d "$_flycam_px4_site/px4_msgs" ] || _flycam_px4_missing+=("px4_msgs (no $_flycam_px4_site/px4_msgs; set FLYCAM_PX4_MSGS)")
if [ ${#_flycam_px4_missing[@]} -eq 0 ]; then
  export FLYCAM_PX4_READY=1
  unset FLYCAM_PX4_MISSING
  case ":${PYTHONPATH:-}:" in *":$_flycam_px4_site:"*) ;; *) export PYTHONPATH="$_flycam_px4_site${PYTHONPATH:+:$PYTHONPATH}" ;; esac
  case ":${LD_LIBRARY_PATH:-}:" in *":$FLYCAM_PX4_MSGS/lib:"*) ;; *) export LD_LIBRARY_PATH="$FLYCAM_PX4_MSGS/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;; esac
  case ":${AMENT_PREFIX_PATH:-}:" in *":$FLYCAM_PX4_MSGS:"*) ;; *) export AMENT_PREFIX_PATH="$FLYCAM_PX4_MSGS${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;; esac
else
  export FLYCAM_PX4_READY=0
  FLYCAM_PX4_MISSING="$(IFS=';'; echo "${_flycam_px4_missing[*]}")"
  export FLYCAM_PX4_MISSING="${FLYCAM_PX4_MISSING//;/; }"
fi
unset _flycam_px4_root _flycam_px4_missing _flycam_px4_site
