#!/usr/bin/env bash
# Load test (docs/benchmarks.md, section "Load test (issue 14)"), release build, loopback:
# 50 concurrent clinic sessions (chapter 3, visit 1: 80 trials each) and a sustained
# ScoreStream stream, h2load on the health check and a perf profile in the same run; four
# runs: records on SQLite and on PostgreSQL (a throwaway cluster by scripts/pg-test.sh),
# each with one and with two assessment replicas. Needs h2load (Debian: nghttp2-client);
# perf (Debian: linux-perf) is optional (no profile without it).
# Usage: scripts/bench/load_test.sh [SESSIONS]   (CARGO_TARGET_DIR is honoured)
set -euo pipefail
cd "$(dirname "$0")/../.."
command -v h2load >/dev/null || { echo "h2load not found: apt-get install nghttp2-client" >&2; exit 1; }
export LOAD_SESSIONS=${1:-50}
echo "machine: $(nproc) cores, $(uname -sr), load: $(cut -d' ' -f1-3 /proc/loadavg)"
cargo test --release -p dyad-tests --test load_test --no-run 2>&1 | tail -n 1
run() {
    cargo test --release -q -p dyad-tests --test load_test -- --ignored --nocapture \
        --test-threads=1 load_test 2>&1 | grep -v '^\s*$' | grep -Ev '^(running|test result)' || true
}
for r in 1 2; do
    echo "== SQLite, $r assessment replica(s)"
    LOAD_REPLICAS=$r run
done
for r in 1 2; do
    echo "== PostgreSQL, $r assessment replica(s)"
    LOAD_REPLICAS=$r scripts/pg-test.sh bash -c "$(declare -f run); run"
done
