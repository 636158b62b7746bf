#!/usr/bin/env bash
# Build the server, start it on a free port with a temporary database, run scripts/smoke.sh against it,
# check that SIGTERM stops it with exit code 0, and stop it whatever happens.
set -euo pipefail
cd "$(dirname "$0")/.."
# The binary `cargo test` builds for the black-box tests (target/debug/taskplace). Building it with the
# test targets keeps the dev-dependencies' features unified as in `cargo test`, so right after it this is
# a no-op (`cargo build --bin` alone would rebuild half the dependencies with other features).
cargo test --locked --no-run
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
