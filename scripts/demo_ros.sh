#!/usr/bin/env bash
# `make demo-ros`: the navigation net driven over real ROS 2 against `gspnr mock-robots`.
#
# Composes models/navigation.yaml, solves a policy, starts the mock robots in the background,
# runs `gspnr execute --backend ros2` for 400 model time units at 20 units per wall second
# (~20 s), then `gspnr report`. Everything stays on the loopback interface
# (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in ROS domain $DOMAIN (default 77); the mock robots
# are always stopped (by their pid), whatever happens.
set -euo pipefail

BIN=${BIN:-.venv/bin}
OUT=${OUT:-out/demo-ros}
DOMAIN=${DOMAIN:-77}
SCALE=${SCALE:-20}
CONFIG=execution/navigation.yaml

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=$DOMAIN
export ROS_LOG_DIR=$OUT/roslog

rm -rf "$OUT"
mkdir -p "$OUT"
"$BIN/gspnr" compose models/navigation.yaml -o "$OUT/net.json"
"$BIN/gspnr" solve "$OUT/net.json" -o "$OUT/policy.npz"

MOCK=
stop_mock() {
  if [ -n "$MOCK" ] && kill -0 "$MOCK" 2>/dev/null; then
    kill -TERM "$MOCK" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$MOCK" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$MOCK" 2>/dev/null || true
    wait "$MOCK" 2>/dev/null || true
  fi
}
trap stop_mock EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

echo "starting mock robots (ROS domain $DOMAIN, loopback only)..."
"$BIN/gspnr" mock-robots "$CONFIG" --time-scale "$SCALE" --seed 1 --domain-id "$DOMAIN" \
  --record "$OUT/mock-record.jsonl" >"$OUT/mock.stdout" 2>"$OUT/mock.stderr" &
MOCK=$!
for _ in $(seq 300); do   # at most 30 s
  grep -qx ready "$OUT/mock.stdout" 2>/dev/null && break
  kill -0 "$MOCK" 2>/dev/null || { echo "mock robots failed:" >&2; cat "$OUT/mock.stderr" >&2; exit 1; }
  sleep 0.1
done
grep -qx ready "$OUT/mock.stdout" || { echo "mock robots not ready after 30 s" >&2; exit 1; }

"$BIN/gspnr" execute "$OUT/net.json" -p "$OUT/policy.npz" --config "$CONFIG" --backend ros2 \
  --time-scale "$SCALE" --max-time 400 --seed 1 --domain-id "$DOMAIN" --log "$OUT/run.jsonl"
stop_mock
"$BIN/gspnr" report "$OUT/run.jsonl" -o "$OUT/report"
echo "demo-ros artifacts in $OUT/ (run.jsonl, mock-record.jsonl, report/)"
