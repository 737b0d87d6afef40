#!/usr/bin/env bash
# The whole test suite, as CI runs it: Rust unit and end-to-end tests (every service on
# 127.0.0.1:0 over a real SQLite file), then the outside-client tests, in which a plain
# Python grpcio client talks to a platform started by `dyad up`.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== installing the Python packages of the outside-client tests"
python3 -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (warnings are errors; unwrap and expect only in tests, benches and examples)"
cargo clippy --locked --workspace --all-targets -- -D warnings
cargo clippy --locked --workspace --lib --bins -- -D warnings -W clippy::unwrap_used -W clippy::expect_used

echo "== cargo test"
cargo build --locked --bin dyad
# A hung test fails the run (with the names of the tests still running) instead of holding CI.
timeout --kill-after=30s 40m cargo test --workspace --locked

echo "== the records suite again, on PostgreSQL (a throwaway cluster; Debian's postgresql installed when missing)"
timeout --kill-after=30s 15m scripts/pg-test.sh cargo test --locked -p dyad-records

echo "== the end-to-end suite again, with records on PostgreSQL (a fresh database per harness)"
timeout --kill-after=30s 20m scripts/pg-test.sh cargo test --locked -p dyad-tests

echo "== outside-client tests (Python grpcio against dyad up)"
work=$(mktemp -d)
target/debug/dyad up --data-dir "$work/data" --addr-file "$work/addrs.json" >"$work/up.log" 2>&1 &
up_pid=$!
cleanup() {
    kill "$up_pid" 2>/dev/null || true
    wait "$up_pid" 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT
for _ in $(seq 1 300); do
    [ -s "$work/addrs.json" ] && break
    if ! kill -0 "$up_pid" 2>/dev/null; then
        echo "dyad up exited early:"; cat "$work/up.log"; exit 1
    fi
    sleep 0.1
done
[ -s "$work/addrs.json" ] || { echo "dyad up did not start in 30 s:"; cat "$work/up.log"; exit 1; }
DYAD_ADDR_FILE="$work/addrs.json" DYAD_DATA_DIR="$work/data" DYAD_BIN=target/debug/dyad python3 -m pytest -q -p no:cacheprovider tests/python
cleanup
trap - EXIT

echo "== browser test (the clinic page in Debian's headless chromium, over chromedriver)"
need=()
[ -x /usr/bin/chromium ] || need+=(chromium)
[ -x /usr/bin/chromedriver ] || need+=(chromium-driver)
if [ ${#need[@]} -gt 0 ]; then
    echo "installing ${need[*]} from Debian's packages"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -qq "${need[@]}" >/dev/null 2>&1 \
        || { apt-get update -qq >/dev/null && apt-get install -y -qq "${need[@]}" >/dev/null; }
fi
DYAD_BIN=target/debug/dyad python3 -m pytest -q -p no:cacheprovider tests/browser

echo "== compose test (deploy/docker-compose.yml on Debian's docker.io; skipped, with the reason, where the daemon cannot start)"
DYAD_BIN=target/debug/dyad bash deploy/test-compose.sh
