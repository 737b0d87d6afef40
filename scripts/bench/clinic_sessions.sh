#!/usr/bin/env bash
# Clinic sessions benchmark (docs/benchmarks.md, section "Clinic sessions"), release build:
# 20 simulated chapter 3 sessions concurrently through one gateway (time per session), then
# h2load at 64 concurrent streams on GetSessionSummary and Reports/GetSessionReport beside
# grpc.health.v1 Health/Check in the same run. Needs h2load (Debian: nghttp2-client).
# Usage: scripts/bench/clinic_sessions.sh   (CARGO_TARGET_DIR is honoured)
# The report reads run twice: as before, and with `grpc-accept-encoding: gzip` (gzip replies).
# Environment (read by the test): DYAD_BENCH_SESSIONS=N sessions instead of 20 (1 to
# measure the reads alone); DYAD_BENCH_CALLS=summary[,health,report,report_json,report_html,
# report_gzip,report_json_gzip,report_html_gzip,records] runs only those h2load phases
# (default: all), e.g. to profile one call; DYAD_BENCH_LOG_DIR=DIR keeps each phase's h2load
# per-request log there (<phase>.log), for latency over time; DYAD_BENCH_REQUESTS=N runs N
# requests per phase instead of 20000 (a steadier p99). h2load runs under /usr/bin/time (Debian:
# time) when it is there, and each phase also prints h2load's own CPU time a request.
set -euo pipefail
cd "$(dirname "$0")/../.."
command -v h2load >/dev/null || { echo "h2load not found: apt-get install nghttp2-client" >&2; exit 1; }
nproc_=$(nproc); echo "machine: $nproc_ cores, $(uname -sr), load: $(cut -d' ' -f1-3 /proc/loadavg)"
cargo test --release -p dyad-tests --test session_bench -- --ignored --nocapture --test-threads=1 \
  bench_clinic_sessions 2>&1 | grep -v '^\s*$' | grep -Ev '^(running|test result)'
