# Sourced by gpu_all.sh and gpu_fastpath.sh: `step NAME CAP COMMAND...` runs COMMAND for at most CAP seconds
# and what is left of the call's budget (``end``, in $SECONDS), logs to $LOGDIR/NAME.log, prints its tail.
step() {
  local name=$1 cap=$2; shift 2
  local left=$((end - SECONDS)); ((left < 10)) && { echo "== $name skipped (no time left)"; return; }
  local t=$((cap < left ? cap : left)) t0=$SECONDS
  timeout "$t" "$@" >"$LOGDIR/$name.log" 2>&1
  echo "== $name rc=$? $((SECONDS - t0)) s"; grep -v '^Module\|^   \|^Warp' "$LOGDIR/$name.log" | tail -n "${TAILN:-12}"
}
