# Sourced by ci-smoke.sh and schemathesis.sh: start the test-profile server on a free port with a
# temporary store, wait until it is ready, and stop it (and remove the store) whatever happens.
#
#   start_server [extra `taskplace serve` flags…]   sets SERVE_DIR, ADDR and SERVER_PID; traps EXIT
#   stop_server                                     idempotent

start_server() {
  SERVE_DIR="$(mktemp -d)"
  local port
  port="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
  ADDR="127.0.0.1:$port"
  target/debug/taskplace serve --addr "$ADDR" --database-url "sqlite://$SERVE_DIR/server.db" "$@" \
    >"$SERVE_DIR/server.log" 2>&1 &
  SERVER_PID=$!
  trap stop_server EXIT
  local ready=0
  for _ in $(seq 1 120); do
    if target/debug/taskplace healthcheck --addr "$ADDR" >/dev/null 2>&1; then ready=1; break; fi
    kill -0 "$SERVER_PID" 2>/dev/null || break
    sleep 0.5
  done
  if [ "$ready" != 1 ]; then
    echo "the server did not become ready:" >&2
    cat "$SERVE_DIR/server.log" >&2
    exit 1
  fi
}

stop_server() {
  if [ -n "${SERVER_PID:-}" ]; then
    kill -TERM "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
  fi
  rm -rf "${SERVE_DIR:-}"
}
