#!/usr/bin/env bash
# Smoke test of a live taskplace server with curl: health, robots, evaluate, a small job followed with
# `curl -N` over Server-Sent Events, and its result. Exits non-zero on the first failure.
#
#   scripts/smoke.sh [BASE_URL]        (default http://127.0.0.1:8080, or $TASKPLACE_URL)
#
# Set SMOKE_EXPECT_STATUS to the terminal status the job must reach (default: succeeded).
set -euo pipefail

BASE="${1:-${TASKPLACE_URL:-http://127.0.0.1:8080}}"
EXPECT="${SMOKE_EXPECT_STATUS:-succeeded}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT

fail() { echo "smoke: FAIL: $*" >&2; exit 1; }
step() { echo "smoke: $*"; }

# curl wrapper: prints the body to $TMP/body, returns the HTTP status.
req() {
  curl -sS --max-time 30 -o "$TMP/body" -w '%{http_code}' "$@"
}

expect() { # expect STATUS DESCRIPTION CURL-ARGS...
  local want="$1" what="$2"; shift 2
  local got
  got="$(req "$@")" || fail "$what: curl failed"
  [ "$got" = "$want" ] || fail "$what: HTTP $got, expected $want: $(head -c 500 "$TMP/body")"
}

json_field() { # json_field FILE EXPR  (python3 keeps this free of jq)
  python3 -c 'import json,sys; v=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {"v": v}))' "$1" "$2"
}

step "health"
expect 200 "GET /healthz" "$BASE/healthz"
expect 200 "GET /readyz" "$BASE/readyz"
expect 200 "GET /metrics" "$BASE/metrics"
grep -q '^taskplace_queue_depth' "$TMP/body" || fail "/metrics has no taskplace_queue_depth"

step "robots"
expect 200 "GET /v1/robots" "$BASE/v1/robots"
grep -q '"puma560"' "$TMP/body" || fail "puma560 not listed"
expect 200 "GET /v1/robots/scara" "$BASE/v1/robots/scara"
expect 404 "GET /v1/robots/kuka" "$BASE/v1/robots/kuka"

# A small job: experiment 1 with one k and two tunneling cycles.
python3 - "$ROOT/examples/experiment1.json" > "$TMP/job.json" <<'PY'
import json, sys
job = json.load(open(sys.argv[1]))
job["k"] = [0.5]
job["optimizer"] = {"max_cycles": 2, "seed": 7}
print(json.dumps(job))
PY

step "evaluate"
expect 200 "POST /v1/evaluate" -H 'content-type: application/json' --data-binary @"$TMP/job.json" "$BASE/v1/evaluate"
[ "$(json_field "$TMP/body" 'len(v["samples"])')" -gt 0 ] || fail "evaluate returned no samples"
expect 422 "POST /v1/evaluate (bad epsilon)" -H 'content-type: application/json' \
  --data-binary '{"robot":"scara","task":{"points":[[0,0.4,0,-0.3],[1,0.3,0,-0.3]],"samples":5},"epsilon":-1}' \
  "$BASE/v1/evaluate"
[ "$(json_field "$TMP/body" 'v["error"]["field"]')" = "epsilon" ] || fail "the error does not name epsilon"

step "submit a job"
expect 202 "POST /v1/jobs" -H 'content-type: application/json' --data-binary @"$TMP/job.json" "$BASE/v1/jobs"
ID="$(json_field "$TMP/body" 'v["id"]')"
[ "$(json_field "$TMP/body" 'v["status"]')" = "queued" ] || fail "a new job is not queued"
step "job $ID"

step "follow its events (curl -N)"
curl -sS -N --max-time 600 "$BASE/v1/jobs/$ID/events" > "$TMP/events" || fail "event stream failed"
grep -q '^event: status' "$TMP/events" || fail "no status event: $(head -c 500 "$TMP/events")"
grep -q '^id: 1$' "$TMP/events" || fail "events have no ids"
LAST="$(grep '^data: ' "$TMP/events" | tail -n 1)"
echo "$LAST" | grep -q "\"status\":\"$EXPECT\"" || fail "the stream did not end with status $EXPECT: $LAST"
step "$(grep -c '^event: iteration' "$TMP/events" || true) iteration events, ends with: $LAST"

step "fetch the result"
expect 200 "GET /v1/jobs/$ID" "$BASE/v1/jobs/$ID"
[ "$(json_field "$TMP/body" 'v["status"]')" = "$EXPECT" ] || fail "job status is not $EXPECT"
if [ "$EXPECT" = "succeeded" ]; then
  [ "$(json_field "$TMP/body" 'len(v["result"]["per_k"])')" = "1" ] || fail "result has no per_k"
fi
expect 200 "GET /v1/jobs" "$BASE/v1/jobs?limit=5"
expect 404 "GET /nope" "$BASE/nope"

step "OK"
