#!/usr/bin/env bash
# The compose test: brings the stack of deploy/docker-compose.yml up on this machine, runs a
# clinic session through the gateway, kills a container and checks that the stack recovers
# without losing the session, then takes it down.
#
# No image registry is reachable here, so the base image is made with debootstrap (Debian's
# packages are) and `docker import`, and the runtime image is deploy/Dockerfile.offline with
# the `dyad` binary built on the host (DYAD_BIN, default target/debug/dyad). Every container
# runs on the host's network and listens on loopback only (deploy/compose.test.yml).
#
# Installs docker.io, docker-compose and debootstrap when they are missing and starts the
# daemon when it is not running. Where the daemon cannot start, it says why and skips (exit
# 0), after `docker-compose config` has still validated the files.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
bin=${DYAD_BIN:-target/debug/dyad}
project=dyadtest
layers=(-f deploy/docker-compose.yml -f deploy/compose.test.yml)

need=()
command -v dockerd >/dev/null || need+=(docker.io)
command -v docker-compose >/dev/null || need+=(docker-compose)
command -v debootstrap >/dev/null || need+=(debootstrap)
if [ ${#need[@]} -gt 0 ]; then
    echo "installing ${need[*]} from Debian's packages"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -qq "${need[@]}" >/dev/null 2>&1 \
        || { apt-get update -qq >/dev/null && apt-get install -y -qq "${need[@]}" >/dev/null; }
fi

echo "-- docker-compose config validates the stack, its postgres profile and the test override"
docker-compose -f deploy/docker-compose.yml config -q
# The postgres profile as documented (its secrets are made by hand: placeholders here, in a
# directory of their own, only for the check).
pgcheck=$(mktemp -d)
for f in pg-password records-url tasks-url gait-url comms-url; do echo placeholder >"$pgcheck/$f"; done
env_for_check=$(mktemp)
sed "s#\./secrets/#$pgcheck/#" deploy/postgres.env >"$env_for_check"
docker-compose -f deploy/docker-compose.yml --env-file "$env_for_check" config -q
# `config` lists every service whatever the profile: check what the profile switches.
docker-compose -f deploy/docker-compose.yml --env-file "$env_for_check" config \
    | /usr/bin/python3 -c '
import sys, yaml
doc = yaml.safe_load(sys.stdin)
svc = doc["services"]
for name in ("postgres", "comms-worker"):
    assert svc[name].get("profiles") == ["postgres"], (name, svc[name].get("profiles"))
for name, s in svc.items():
    if name not in ("postgres", "comms-worker"):
        assert not s.get("profiles"), f"{name} is in a profile"
for store in ("records", "tasks", "gait", "comms"):
    f = doc["secrets"][f"{store}-url"]["file"]
    assert "/sqlite/" not in f, f"{store}: the postgres env file leaves its URL at {f}"
assert svc["comms-trainer"]["environment"]["DYAD_COMMS_EXTERNAL_WORKERS"] == "1"
'
grep -qx 'COMPOSE_PROFILES=postgres' deploy/postgres.env \
    || { echo "deploy/postgres.env does not switch the postgres profile on"; exit 1; }
rm -rf "$pgcheck" "$env_for_check"
DYAD_IMAGE=dyad:test docker-compose "${layers[@]}" config -q
work=$(mktemp -d)
# Compose merges port lists, so an override cannot take the gateway's published port away,
# and a published port is refused on the host network: the test runs the merged file with
# the `ports` of host-network services dropped, everything else as the two files say.
DYAD_IMAGE=dyad:test docker-compose "${layers[@]}" config >"$work/merged.yml"
/usr/bin/python3 - "$work/merged.yml" "$work/stack.yml" <<'PY'
import sys, yaml
doc = yaml.safe_load(open(sys.argv[1]))
for svc in doc["services"].values():
    if svc.get("network_mode") == "host":
        svc.pop("ports", None)
yaml.safe_dump(doc, open(sys.argv[2], "w"), sort_keys=False)
PY
compose=(docker-compose -p "$project" --project-directory "$root/deploy" -f "$work/stack.yml")

if ! docker info >/dev/null 2>&1; then
    echo "-- starting dockerd"
    (dockerd >/tmp/dyad-dockerd.log 2>&1 &)
    for _ in $(seq 1 60); do docker info >/dev/null 2>&1 && break; sleep 0.5; done
fi
if ! docker info >/dev/null 2>&1; then
    echo "SKIPPED: the Docker daemon does not start on this machine:"
    tail -5 /tmp/dyad-dockerd.log 2>/dev/null || true
    rm -rf "$work"
    exit 0
fi

cleanup() {
    status=$?
    if [ "$status" != 0 ]; then
        echo "-- the stack's last log lines"
        "${compose[@]}" logs --no-color --tail 15 2>&1 || true
    fi
    DYAD_IMAGE=dyad:test "${compose[@]}" down -v --remove-orphans >/dev/null 2>&1 || true
    rm -rf "$work"
}
trap cleanup EXIT

if ! docker image inspect dyad-base:bookworm >/dev/null 2>&1; then
    echo "-- base image: debootstrap bookworm (minbase) and docker import"
    debootstrap --variant=minbase bookworm "$work/rootfs" http://deb.debian.org/debian >"$work/debootstrap.log" 2>&1 \
        || { tail -20 "$work/debootstrap.log"; exit 1; }
    tar -C "$work/rootfs" -c . | docker import - dyad-base:bookworm >/dev/null
    rm -rf "$work/rootfs"
fi

echo "-- runtime image from $bin"
mkdir -p "$work/ctx"
cp "$bin" "$work/ctx/dyad"
docker build -q -f deploy/Dockerfile.offline --build-arg BASE=dyad-base:bookworm -t dyad:test "$work/ctx" >/dev/null

echo "-- stack up"
DYAD_IMAGE=dyad:test "${compose[@]}" up -d --no-build
services=(gateway device-sim records assessment comms-trainer task-library gait)
wait_healthy() {
    for _ in $(seq 1 120); do
        local all=1
        for s in "${services[@]}"; do
            id=$("${compose[@]}" ps -q "$s")
            st=$(docker inspect -f '{{.State.Health.Status}}' "$id" 2>/dev/null || echo missing)
            [ "$st" = healthy ] || all=0
        done
        [ $all = 1 ] && return 0
        sleep 1
    done
    echo "the stack did not become healthy in 120 s:"
    for s in "${services[@]}"; do
        id=$("${compose[@]}" ps -q "$s"); echo "$s: $(docker inspect -f '{{.State.Status}} {{.State.Health.Status}}' "$id")"
    done
    "${compose[@]}" logs --no-color --tail 20
    return 1
}
wait_healthy
echo "   every service healthy"

# The admin token `init` made, read from the data volume the way an operator would.
gw=$("${compose[@]}" ps -q gateway)
token=$(docker exec "$gw" sh -c 'cat "$DYAD_DATA_DIR/local-admin.token"')
export DYAD_TEST_TOKEN=$token DYAD_TEST_GATEWAY=127.0.0.1:28051

echo "-- a session through the gateway"
python3 deploy/compose_session.py run compose-S1

echo "-- kill -9 the records container's process; the stack must recover"
rec=$("${compose[@]}" ps -q records)
started=$(docker inspect -f '{{.State.StartedAt}}' "$rec")
kill -9 "$(docker inspect -f '{{.State.Pid}}' "$rec")"
for _ in $(seq 1 60); do
    now=$(docker inspect -f '{{.State.StartedAt}}' "$rec")
    [ "$now" != "$started" ] && break
    sleep 1
done
[ "$(docker inspect -f '{{.State.StartedAt}}' "$rec")" != "$started" ] || { echo "records was not restarted"; exit 1; }
wait_healthy
echo "   records restarted ($(docker inspect -f '{{.RestartCount}}' "$rec") restart) and healthy"

echo "-- the session is still there, and a second one runs"
python3 deploy/compose_session.py check compose-S1
python3 deploy/compose_session.py run compose-S2

echo "-- kill -9 the gateway in the middle of a session; it restarts and the session finishes"
python3 deploy/compose_session.py start compose-S3
for _ in $(seq 1 120); do
    [ "$(python3 deploy/compose_session.py progress compose-S3)" -ge 2 ] && break
    sleep 0.5
done
echo "   $(python3 deploy/compose_session.py progress compose-S3) trials stored when the gateway is killed"
gw=$("${compose[@]}" ps -q gateway)
started=$(docker inspect -f '{{.State.StartedAt}}' "$gw")
kill -9 "$(docker inspect -f '{{.State.Pid}}' "$gw")"
for _ in $(seq 1 60); do
    [ "$(docker inspect -f '{{.State.StartedAt}}' "$gw")" != "$started" ] && break
    sleep 1
done
[ "$(docker inspect -f '{{.State.StartedAt}}' "$gw")" != "$started" ] || { echo "the gateway was not restarted"; exit 1; }
wait_healthy
python3 deploy/compose_session.py wait compose-S3

echo "-- stack down"
DYAD_IMAGE=dyad:test "${compose[@]}" down -v --remove-orphans >/dev/null
trap - EXIT
rm -rf "$work"
echo "compose test passed"
