#!/usr/bin/env bash
# SIGKILL at random moments (serial run with periodic checkpoints): every killed run's .partial file must stay
# readable and resume to a file identical to the uninterrupted run's. Usage: sigkill_stress.sh GRANFLOW PYTHON [TRIALS]
# A trial whose run finished before the kill, or had no checkpoint yet, is skipped (reported). Exit 0 when every
# killed run resumed identically and at least one trial was a real kill.
set -u
G="$1"
PY="$2"
TRIALS=${3:-10}
HERE="$(cd "$(dirname "$0")" && pwd)"
S="$HERE/pour-silo.yaml"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
RUN=(simulate "$S" --steps 600000 --checkpoint-every 7000)
"$G" -q "${RUN[@]}" -o "$T/straight.h5" >/dev/null 2>&1
ok=0 bad=0 skipped=0
for i in $(seq 1 "$TRIALS"); do
  rm -f "$T"/k.h5*
  "$G" -q "${RUN[@]}" -o "$T/k.h5" >/dev/null 2>&1 &
  pid=$!
  sleep "$("$PY" -c "import random; print(0.3 + random.random() * 2.5)")"
  kill -9 "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
  if [ -e "$T/k.h5" ] || [ ! -e "$T/k.h5.checkpoint" ]; then skipped=$((skipped + 1)); continue; fi
  if "$G" info --partial "$T/k.h5.partial" >/dev/null 2>"$T/err" &&
    "$G" -q "${RUN[@]}" -o "$T/k.h5" --resume "$T/k.h5.checkpoint" >/dev/null 2>>"$T/err" &&
    "$PY" "$HERE/compare_runs.py" "$T/straight.h5" "$T/k.h5" 0 >/dev/null 2>>"$T/err"; then
    ok=$((ok + 1))
  else
    bad=$((bad + 1))
    echo "trial $i: the killed run did not resume identically:"
    cat "$T/err"
  fi
done
echo "$ok killed runs resumed identically, $bad failed, $skipped trials without a kill"
[ "$bad" -eq 0 ] && [ "$ok" -gt 0 ]
