#!/usr/bin/env bash
# Engine against the Ceres Solver peer (issue 14): whole processes side by side in one run on
# this machine, alternating, on the peer's own block (`../shared/peers/ceres/blocks.py`).
#
#   bash benches/ceres_peer.sh [tiny|small|medium|large] [runs]     # default: medium 3
#
# Needs Debian's libceres-dev (and libopenblas-dev, python3-venv) for the peer: without them it
# says so and stops (exit 3); the CI suite never runs it. Nothing is written under ../shared:
# the peer is built, and the block generated, in a temporary folder (CERES_PEER_WORK keeps it).
# Reports per program the median wall time and peak RSS (GNU time), dgcal's per image
# observation, and the ratio dgcal / Ceres (issue 14's target: ≤ 0.2).
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${1:-medium}
RUNS=${2:-3}
PEER=${CERES_PEER:-../shared/peers/ceres}
[ -f /usr/include/ceres/ceres.h ] || {
    echo "libceres-dev is not installed (apt-get install libceres-dev libopenblas-dev python3-venv)" >&2
    exit 3
}
[ -x /usr/bin/time ] || { echo "GNU time is required (apt-get install time)" >&2; exit 3; }
[ -d "$PEER" ] || { echo "no Ceres peer at $PEER (set CERES_PEER)" >&2; exit 3; }

WORK=${CERES_PEER_WORK:-$(mktemp -d)}
[ -n "${CERES_PEER_WORK:-}" ] || trap 'rm -rf "$WORK"' EXIT
export CERES_PEER_DATA="$WORK/data"
mkdir -p "$CERES_PEER_DATA"

cargo build --release --quiet
BIN=$PWD/target/release/dgcal
[ -x "$WORK/build/ceres_ba" ] || sh "$PEER/build.sh" "$WORK/build" >/dev/null
if [ ! -x "$WORK/venv/bin/python" ]; then
    python3 -m venv "$WORK/venv"
    "$WORK/venv/bin/pip" install -q numpy scipy
fi
if [ ! -f "$CERES_PEER_DATA/$SIZE.bin" ]; then
    (cd "$PEER" && "$WORK/venv/bin/python" blocks.py "$SIZE" >/dev/null &&
        "$WORK/venv/bin/python" prepare.py "$SIZE" >/dev/null)
fi
OBS=$(python3 -c "import json,sys; print(len(json.load(open(sys.argv[1]))['observations']))" \
    "$CERES_PEER_DATA/$SIZE.flight.json")

measure() { # label, command...: one line "label seconds kilobytes"
    local label=$1
    shift
    /usr/bin/time -f "$label %e %M" "$@" 2>&1 >/dev/null | tail -1
}
: >"$WORK/times"
for _ in $(seq "$RUNS"); do
    measure ceres "$WORK/build/ceres_ba" "$CERES_PEER_DATA/$SIZE.bin" --analytic --radius 1e8 \
        --threads "$(nproc)" >>"$WORK/times"
    measure dgcal "$BIN" adjust "$CERES_PEER_DATA/$SIZE.flight.json" --compact \
        -o "$WORK/$SIZE.result.json" >>"$WORK/times"
done
python3 - "$WORK/times" "$SIZE" "$OBS" "$(nproc)" <<'PY'
import statistics, sys
rows = [line.split() for line in open(sys.argv[1]) if line.strip()]
size, obs, cores = sys.argv[2], int(sys.argv[3]), sys.argv[4]
med = {}
for name in ("ceres", "dgcal"):
    t = [float(r[1]) for r in rows if r[0] == name]
    kb = max(int(r[2]) for r in rows if r[0] == name)
    med[name] = statistics.median(t)
    print(f"{name:6s} {size}: median {med[name]:.2f} s of {t}, peak RSS {kb / 1024:.0f} MiB"
          + (f" ({kb * 1024 / obs:.0f} B per image observation)" if name == "dgcal" else ""))
print(f"{size}: {obs} image observations, {cores} cores; dgcal / Ceres = "
      f"{med['dgcal'] / med['ceres']:.2f} (whole processes: parse, solve, statistics, write)")
PY
