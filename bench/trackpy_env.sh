# Sourced by bench/trackpy_*.sh (bench only): the Python that runs trackpy, with its dependencies.
#
#   source bench/trackpy_env.sh SCRIPT_NAME TRACKPY_SRC
#
# Sets py=/usr/bin/python3. Needs Debian's python3-numpy, python3-scipy, python3-pandas and python3-pil
# (installed with apt-get when missing and run as root, else an error naming them). TRACKPY_SRC (may be
# empty: an installed trackpy) goes first on PYTHONPATH; trackpy's one other dependency, looseversion, is
# shimmed with distutils' LooseVersion when absent (a temporary folder removed on exit).
py=/usr/bin/python3
if ! "$py" -c 'import numpy, scipy, pandas, PIL' 2>/dev/null; then
  if [[ $(id -u) == 0 ]]; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3-numpy python3-scipy \
      python3-pandas python3-pil >/dev/null
  else
    echo "$1: needs python3-numpy python3-scipy python3-pandas python3-pil (apt-get)" >&2
    exit 1
  fi
fi
shim=$(mktemp -d)
trap 'rm -rf "$shim"' EXIT
if ! "$py" -c 'import looseversion' 2>/dev/null; then
  printf 'import warnings\nwith warnings.catch_warnings():\n    warnings.simplefilter("ignore")\n    from distutils.version import LooseVersion\n' \
    >"$shim/looseversion.py"
fi
export PYTHONPATH="${2:+$2:}$shim${PYTHONPATH:+:$PYTHONPATH}"
