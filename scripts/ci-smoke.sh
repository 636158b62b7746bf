#!/usr/bin/env bash
# Build the server, start it on a free port with a temporary database, run scripts/smoke.sh against it,
# check that SIGTERM stops it with exit code 0, and stop it whatever happens.
set -euo pipefail
cd "$(dirname "$0")/.."
# The test profile: `cargo test` has just built these artifacts, so this only links the binary.
cargo build --locked --profile test --bin taskplace
SMOKE_DIR="$(mktemp -d)"
PORT="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
ADDR="127.0.0.1:$PORT"
target/debug/taskplace serve --addr "$ADDR" --database-url "sqlite://$SMOKE_DIR/smoke.db" \
  >"$SMOKE_DIR/server.log" 2>&1 &
SERVER_PID=$!
stop_server() {
  kill -TERM "$SERVER_PID" 2>/dev/null || true
  wait "$SERVER_PID" 2>/dev/null || true
  rm -rf "$SMOKE_DIR"
}
trap stop_server EXIT
ready=0
for _ in $(seq 1 120); do
  if target/debug/taskplace healthcheck --addr "$ADDR" >/dev/null 2>&1; then ready=1; break; fi
  kill -0 "$SERVER_PID" 2>/dev/null || break
  sleep 0.5
done
if [ "$ready" != 1 ]; then
  echo "the server did not become ready:" >&2
  cat "$SMOKE_DIR/server.log" >&2
  exit 1
fi
if ! scripts/smoke.sh "http://$ADDR"; then
  echo "--- server log ---" >&2
  cat "$SMOKE_DIR/server.log" >&2
  exit 1
fi
# Graceful shutdown on SIGTERM exits 0.
kill -TERM "$SERVER_PID"
wait "$SERVER_PID"
trap 'rm -rf "$SMOKE_DIR"' EXIT
echo "smoke test and graceful shutdown: OK"
