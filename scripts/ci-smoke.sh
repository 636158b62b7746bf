#!/usr/bin/env bash
# Build the server, start it on a free port with a temporary database, run scripts/smoke.sh against it,
# check that SIGTERM stops it with exit code 0, and stop it whatever happens.
set -euo pipefail
cd "$(dirname "$0")/.."
# The test profile: `cargo test` has just built these artifacts, so this only links the binary.
cargo build --locked --profile test --bin taskplace
. scripts/serve-lib.sh
start_server
if ! scripts/smoke.sh "http://$ADDR"; then
  echo "--- server log ---" >&2
  cat "$SERVE_DIR/server.log" >&2
  exit 1
fi
# Graceful shutdown on SIGTERM exits 0.
kill -TERM "$SERVER_PID"
wait "$SERVER_PID"
SERVER_PID=
echo "smoke test and graceful shutdown: OK"
