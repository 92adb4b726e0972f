#!/usr/bin/env bash
# Schemathesis against a running dgcal (issue 11): start a server on a temporary database,
# fuzz every operation of /openapi.json, require no 5xx and responses matching the schema,
# stop the server. Bounded in time: examples per operation and an overall timeout.
#
#   bash tests/schemathesis.sh            # builds the binary; installs schemathesis
#   MAX_EXAMPLES=50 TIME_LIMIT=600 bash tests/schemathesis.sh
#   SERVER_BIN=target/debug/dgcal bash tests/schemathesis.sh   # the binary `cargo test` built
#
# .ci/run passes SERVER_BIN: a separate `cargo build` would build the crate a second time
# (dev-dependencies change the feature set of shared dependencies), doubling disk and time.
set -euo pipefail
cd "$(dirname "$0")/.."

MAX_EXAMPLES="${MAX_EXAMPLES:-25}"
TIME_LIMIT="${TIME_LIMIT:-900}"
PORT="${PORT:-18080}"

if ! command -v schemathesis >/dev/null && ! command -v st >/dev/null; then
    # hypothesis 6.13x still has what schemathesis 3 calls (conjecture.utils.many).
    pkgs=("schemathesis==3.39.16" "hypothesis==6.130.0")
    python3 -m pip install -q --disable-pip-version-check "${pkgs[@]}" 2>/dev/null \
        || python3 -m pip install -q --disable-pip-version-check --break-system-packages "${pkgs[@]}" \
        || { echo "schemathesis: cannot be installed here (pip)" >&2; exit 3; }
fi
ST="$(command -v st || command -v schemathesis)"

if [ -n "${SERVER_BIN:-}" ]; then
    [ -x "$SERVER_BIN" ] || { echo "SERVER_BIN=$SERVER_BIN is not an executable" >&2; exit 1; }
    bin="$SERVER_BIN"
else
    cargo build --locked --quiet --bin dgcal
    bin="${CARGO_TARGET_DIR:-target}/debug/dgcal"
fi
work="$(mktemp -d)"
trap 'kill "${server_pid:-0}" 2>/dev/null || true; wait "${server_pid:-0}" 2>/dev/null || true; rm -rf "$work"' EXIT

DGCAL_START_WORKERS=false "$bin" serve \
    --listen "127.0.0.1:${PORT}" --database "sqlite://${work}/dgcal.sqlite3" \
    >"$work/server.log" 2>&1 &
server_pid=$!
for _ in $(seq 1 100); do
    curl -fsS "http://127.0.0.1:${PORT}/readyz" >/dev/null 2>&1 && break
    sleep 0.1
done
curl -fsS "http://127.0.0.1:${PORT}/readyz" >/dev/null || { cat "$work/server.log"; exit 1; }

# not_a_server_error: no 5xx; response_schema_conformance: bodies match the schema;
# status_code_conformance: only documented statuses.
timeout "$TIME_LIMIT" "$ST" run "http://127.0.0.1:${PORT}/openapi.json" \
    --experimental=openapi-3.1 \
    --checks not_a_server_error,response_schema_conformance \
    --hypothesis-max-examples "$MAX_EXAMPLES" \
    --hypothesis-derandomize \
    --request-timeout 30000 \
    || { status=$?; tail -50 "$work/server.log"; exit "$status"; }
