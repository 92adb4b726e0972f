#!/usr/bin/env bash
# Service benchmark (issue 3, "Performance"): ingest throughput, end-to-end adjusted flights per
# second, and read latency under load, with wrk against a release build on loopback.
#
#   bash benches/service_load.sh            # needs wrk (apt-get install wrk)
#   bash benches/service_load.sh postgres   # the same ingest and end-to-end runs, one instance
#                                           # on PostgreSQL (issue 13)
#   bash benches/service_load.sh postgres2  # two instances on one PostgreSQL database
#
# The PostgreSQL modes use PG_URL (an empty database) or start a throw-away cluster with
# tests/postgres.sh. Instances, PostgreSQL and wrk all share this machine's cores.
#
# Every request goes to 127.0.0.1 only; each wrk run is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v wrk >/dev/null || { echo "wrk is required: apt-get install wrk" >&2; exit 1; }
cargo build --release --quiet
BIN=target/release/dgcal
WORK=$(mktemp -d)
PORT=${PORT:-18080}
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$WORK"' EXIT

"$BIN" simulate --scenario paper --days 1 --seed 1 --out "$WORK/sim" >/dev/null
DOC=$(ls "$WORK"/sim/*.flight.json | head -1)
INST=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['installation'])" "$DOC")
# A template whose flight_id wrk replaces by a counter: every post is a new flight.
python3 - "$DOC" "$WORK/template.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); d["flight_id"] = "__ID__"
open(sys.argv[2], "w").write(json.dumps(d))
PY
# Ids unique across wrk's threads (each has its own Lua state and the same random seed) and
# across wrk processes (__RUN__, replaced per process): every post is a new flight, never a
# repeat.
cat > "$WORK/post-template.lua" <<LUA
local f = io.open("$WORK/template.json"); local body = f:read("*a"); f:close()
local counter = 0
local threads = 0
function setup(thread)
  threads = threads + 1
  thread:set("tid", threads)
end
request = function()
  counter = counter + 1
  local id = string.format("bench-__RUN__-%d-%d", tid or 0, counter)
  return wrk.format("POST", "/v1/installations/$INST/flights", {["Content-Type"] = "application/json"}, (body:gsub("__ID__", id)))
end
LUA
post_script() { # run name: a Lua script whose ids no other run repeats
    sed "s/__RUN__/$1-$$-$RANDOM/" "$WORK/post-template.lua" > "$WORK/post-$1.lua"
    echo "$WORK/post-$1.lua"
}

MODE=${1:-sqlite}
if [ "$MODE" != sqlite ]; then
    if [ -z "${PG_URL:-}" ]; then
        # Under /tmp itself: the cluster's owner (postgres, when run as root) must reach it.
        PG_DIR=$(mktemp -d /tmp/dgcal-bench-pg.XXXXXX)
        rmdir "$PG_DIR"
        PG_URL=$(bash tests/postgres.sh start "$PG_DIR")
        trap 'kill $(jobs -p) 2>/dev/null || true; bash tests/postgres.sh stop "$PG_DIR" >/dev/null 2>&1 || true; rm -rf "$WORK"' EXIT
    fi
    INSTANCES=1
    [ "$MODE" = postgres2 ] && INSTANCES=2
    count() { psql -qtA "$PG_URL" -c "select count(*) from jobs where state in ($1)"; }
    start_instance() { # port, start workers
        DGCAL_START_WORKERS=$2 "$BIN" serve --listen 127.0.0.1:$1 --database "$PG_URL" >>"$WORK/serve.log" 2>&1 &
        for _ in $(seq 100); do curl -sf "http://127.0.0.1:$1/healthz" >/dev/null && return; sleep 0.1; done
        echo "server did not start" >&2; cat "$WORK/serve.log" >&2; exit 1
    }
    echo "== $MODE: ingest (workers off), $INSTANCES instance(s), 8 connections in all, 10 s"
    for i in $(seq 0 $((INSTANCES - 1))); do start_instance $((PORT + i)) false; done
    for i in $(seq 0 $((INSTANCES - 1))); do
        wrk -t$((2 / INSTANCES)) -c$((8 / INSTANCES)) -d10s --latency -s "$(post_script "i$i")" \
            "http://127.0.0.1:$((PORT + i))" > "$WORK/wrk-$i.txt" &
    done
    wait $(jobs -p | tail -n "$INSTANCES")
    for i in $(seq 0 $((INSTANCES - 1))); do sed -n '1,12p' "$WORK/wrk-$i.txt"; done
    grep -h "Requests/sec" "$WORK"/wrk-*.txt | awk '{s += $2} END {printf "acknowledged posts/s, all instances: %.0f\n", s}'
    kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true
    QUEUED=$(count "'queued'")
    echo "== $MODE: end to end, $QUEUED queued flights adjusted by $INSTANCES instance(s)"
    START=$(date +%s.%N)
    for i in $(seq 0 $((INSTANCES - 1))); do start_instance $((PORT + i)) true; done
    while [ "$(count "'queued','running'")" != 0 ]; do sleep 0.5; done
    END=$(date +%s.%N)
    python3 -c "import sys; n, t = int(sys.argv[1]), float(sys.argv[3]) - float(sys.argv[2]); print(f'{n} flights in {t:.1f} s: {n / t:.0f} flights/s')" "$QUEUED" "$START" "$END"
    exit 0
fi

serve() {
    DGCAL_START_WORKERS=$1 "$BIN" serve --listen 127.0.0.1:$PORT --database "sqlite://$WORK/bench.sqlite3" >"$WORK/serve.log" 2>&1 &
    for _ in $(seq 100); do curl -sf "http://127.0.0.1:$PORT/healthz" >/dev/null && return; sleep 0.1; done
    echo "server did not start" >&2; cat "$WORK/serve.log" >&2; exit 1
}

echo "== ingest (workers off): acknowledged posts per second, 2 threads, 8 connections, 10 s"
serve false
wrk -t2 -c8 -d10s --latency -s "$(post_script sqlite)" "http://127.0.0.1:$PORT" | sed -n '1,20p'
kill %1; wait %1 2>/dev/null || true

QUEUED=$(sqlite3 "$WORK/bench.sqlite3" "select count(*) from jobs where state = 'queued'")
echo "== end to end: $QUEUED queued flights adjusted by the worker pool (2 cores)"
START=$(date +%s.%N)
serve true
while [ "$(sqlite3 "$WORK/bench.sqlite3" "select count(*) from jobs where state in ('queued','running')")" != 0 ]; do sleep 0.5; done
END=$(date +%s.%N)
python3 -c "import sys; n, t = int(sys.argv[1]), float(sys.argv[3]) - float(sys.argv[2]); print(f'{n} flights in {t:.1f} s: {n / t:.0f} flights/s')" "$QUEUED" "$START" "$END"

FLIGHT=$(sqlite3 "$WORK/bench.sqlite3" "select flight_id from flights limit 1")
echo "== result reads: GET .../flights/$FLIGHT/result, 2 threads, 16 connections, 10 s"
wrk -t2 -c16 -d10s --latency "http://127.0.0.1:$PORT/v1/installations/$INST/flights/$FLIGHT/result" | sed -n '1,20p'
if curl -sf "http://127.0.0.1:$PORT/v1/installations/$INST/stability" >/dev/null; then
    echo "== stability report reads: GET .../stability, 2 threads, 16 connections, 10 s"
    wrk -t2 -c16 -d10s --latency "http://127.0.0.1:$PORT/v1/installations/$INST/stability" | sed -n '1,20p'
fi
kill %1; wait %1 2>/dev/null || true

# Memory under large bodies (issue 11): 8 concurrent posts of a 50 MB document (the template
# padded with white space between tokens: still valid JSON that the parser must read). Peak
# RSS is the server's VmHWM from /proc after the posts; the body memory budget
# (body_memory_budget_bytes) bounds how many such bodies are held at once.
echo "== memory: 8 concurrent 50 MB posts, peak RSS of the server"
python3 - "$WORK/template.json" "$WORK/large.json" <<'PY'
import sys
body = open(sys.argv[1]).read()
pad = " " * (50 * 1024 * 1024 - len(body))
# White space between tokens is JSON; the document stays valid and identical once parsed.
open(sys.argv[2], "w").write(body[:1] + pad + body[1:])
PY
serve false
PID=$(jobs -p %1)
for i in $(seq 8); do
    sed "s/__ID__/large-$i/" "$WORK/large.json" > "$WORK/large-$i.json"
done
for i in $(seq 8); do
    curl -s -o /dev/null -w "post $i: %{http_code} in %{time_total} s\n" -X POST \
        -H 'Content-Type: application/json' --data-binary @"$WORK/large-$i.json" \
        "http://127.0.0.1:$PORT/v1/installations/$INST/flights" &
done
wait $(jobs -p | grep -v "^$PID$") 2>/dev/null || true
grep -E "VmHWM|VmRSS" "/proc/$PID/status"
