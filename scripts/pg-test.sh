#!/usr/bin/env bash
# A throwaway PostgreSQL cluster for tests (issue 14).
#
#   scripts/pg-test.sh COMMAND [ARG...]   start a cluster, run COMMAND with DYAD_TEST_PG_URL
#                                         set to its URL, then stop and remove the cluster;
#                                         exits with COMMAND's status
#   scripts/pg-test.sh --watch PID        start a cluster, print its URL on one line, and
#                                         remove it once process PID has exited (the tests'
#                                         own cluster when DYAD_TEST_PG_URL is not set)
#
# The cluster is made with initdb and pg_ctl from /usr/lib/postgresql/*/bin (Debian's
# packages; installed with apt-get when missing and we are root) in a temporary directory,
# listens on 127.0.0.1 on a random free port and on a socket in that directory, trusts local
# connections (nothing else can reach it) and holds nothing but test data.
# As root, the server runs as the `postgres` user, since PostgreSQL refuses to run as root.
set -euo pipefail

die() {
    echo "pg-test: $*" >&2
    exit 1
}

bindir() {
    local d
    d=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
    if [[ -n "$d" && -x "$d/initdb" && -x "$d/pg_ctl" ]]; then
        echo "$d"
    fi
}

BIN=$(bindir)
if [[ -z "$BIN" ]]; then
    if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
        echo "pg-test: PostgreSQL is missing; installing Debian's postgresql package" >&2
        DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends postgresql >&2 ||
            { apt-get update >&2 && DEBIAN_FRONTEND=noninteractive \
                apt-get install -y --no-install-recommends postgresql >&2; }
        BIN=$(bindir)
    fi
    [[ -n "$BIN" ]] || die "no PostgreSQL binaries in /usr/lib/postgresql/*/bin (apt-get install postgresql)"
fi

[[ $# -ge 1 ]] || die "usage: $0 COMMAND [ARG...] | --watch PID"

DIR=$(mktemp -d /tmp/dyad-pg.XXXXXX)
RUN=()
if [[ $(id -u) -eq 0 ]]; then
    id postgres >/dev/null 2>&1 || die "running as root, and there is no postgres user to run the server"
    chown postgres: "$DIR"
    RUN=(runuser -u postgres --)
fi

cleanup() {
    "${RUN[@]}" "$BIN/pg_ctl" -D "$DIR/data" -m immediate -w stop >/dev/null 2>&1 || true
    rm -rf "$DIR"
}

# A free port: bind port 0 and read what the kernel chose (a race with other binders is
# possible but unlikely, and then pg_ctl fails loudly).
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')

start() {
    "${RUN[@]}" "$BIN/initdb" -D "$DIR/data" -U dyad --auth=trust -E UTF8 --no-locale \
        >"$DIR/initdb.log" 2>&1 || { cat "$DIR/initdb.log" >&2; die "initdb failed"; }
    # fsync stays on: the crash tests rely on committed transactions surviving SIGKILL.
    "${RUN[@]}" "$BIN/pg_ctl" -D "$DIR/data" -l "$DIR/server.log" -w -t 60 \
        -o "-c listen_addresses=127.0.0.1 -p $PORT -k $DIR -c max_connections=200" start \
        >/dev/null || { cat "$DIR/server.log" >&2; die "pg_ctl start failed"; }
    "${RUN[@]}" "$BIN/createdb" -h "$DIR" -p "$PORT" -U dyad dyad
}

URL="postgres://dyad@127.0.0.1:$PORT/dyad"

if [[ "$1" == "--watch" ]]; then
    [[ $# -eq 2 ]] || die "usage: $0 --watch PID"
    WATCHED=$2
    trap cleanup EXIT
    start
    echo "$URL"
    # Detach from the caller's pipe, then wait for it to go.
    exec >/dev/null 2>&1 </dev/null
    while kill -0 "$WATCHED" 2>/dev/null; do sleep 1; done
    exit 0
fi

trap cleanup EXIT INT TERM
start
echo "pg-test: PostgreSQL $("$BIN/postgres" --version | awk '{print $3}') at $URL" >&2
set +e
DYAD_TEST_PG_URL="$URL" "$@"
status=$?
set -e
exit $status
