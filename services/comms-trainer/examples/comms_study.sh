#!/usr/bin/env bash
# The network studies of docs/comms-results.md: runs (T-maze unless COMMS_ENV says otherwise) of every condition and seed,
# JOBS side by side, each writing OUT/CONDITION-SEED/ (config, metrics, curve, protocol) and
# OUT/CONDITION-SEED.json (the final JSON line, with a greedy evaluation of 200 episodes).
#
#   cargo build --release -p dyad-comms-trainer --example comms
#   services/comms-trainer/examples/comms_study.sh OUT JOBS "SEEDS" [CONDITION...] -- [train flags]
#
# CONDITION is one of situated, cheap-talk, fixed-penalty, curriculum, situated-none (no
# visibility); the default is all five. The train flags after "--" are passed to every run
# (the study's settings); runs whose JSON exists are skipped, so a stopped study continues.
# COMMS_ENV (default tmaze) names the environment: tmaze, dead-ends or four-rooms.
# Then: python3 services/comms-trainer/examples/comms_plots.py PREFIX situated='OUT/situated-*' ...
set -euo pipefail
out=$1
jobs=$2
seeds=$3
shift 3
conds=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
    conds+=("$1")
    shift
done
[ "${1:-}" = "--" ] && shift
[ ${#conds[@]} -eq 0 ] && conds=(situated cheap-talk fixed-penalty curriculum situated-none)
bin=${COMMS_BIN:-${CARGO_TARGET_DIR:-target}/release/examples/comms}
env=${COMMS_ENV:-tmaze}
mkdir -p "$out"
run() {
    local cond=$1 seed=$2
    shift 2
    local regime=$cond vis=partial
    if [ "$cond" = situated-none ]; then
        regime=situated
        vis=none
    fi
    local name="$out/$cond-$seed"
    [ -s "$name.json" ] && return 0
    rm -rf "$name"
    /usr/bin/time -f "%e %U" -o "$name.time" "$bin" train --env "$env" --regime "$regime" \
        --visibility "$vis" --seed "$seed" --checkpoint-every 0 --greedy-eval 200 \
        --output "$name" "$@" >"$name.json.tmp" 2>/dev/null
    mv "$name.json.tmp" "$name.json"
}
for seed in $seeds; do
    for cond in "${conds[@]}"; do
        while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do
            sleep 1
        done
        run "$cond" "$seed" "$@" &
    done
done
wait
