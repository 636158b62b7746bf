#!/usr/bin/env bash
# Schemathesis against the committed OpenAPI document (openapi/openapi.json) on a live server: every
# answer must be no server error and conform to the document (status code, content type, body schema,
# headers). The server is the binary `cargo test` builds (target/debug/taskplace; see scripts/ci-smoke.sh),
# started on a free port with a temporary store and stopped whatever happens. Schemathesis lives in a virtualenv under target/ (created once, then reused).
#
#   scripts/schemathesis.sh                  # bounded run, as in CI
#   SCHEMATHESIS_EXAMPLES=200 SCHEMATHESIS_SEED=1 scripts/schemathesis.sh   # a longer / another run
set -euo pipefail
cd "$(dirname "$0")/.."

SCHEMATHESIS_VERSION=4.32.5
VENV=target/schemathesis-venv
EXAMPLES="${SCHEMATHESIS_EXAMPLES:-100}"
SEED="${SCHEMATHESIS_SEED:-2010}"

if ! "$VENV/bin/schemathesis" --version 2>/dev/null | grep -qx "schemathesis, version $SCHEMATHESIS_VERSION"; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$SCHEMATHESIS_VERSION"
fi

# Up to date after `cargo test`: this only checks (see scripts/ci-smoke.sh).
cargo test --locked --no-run

# A small queue so that schemathesis sees 429 too; one job computing at a time on the 2 cores. With an API
# key, as in production: every request goes through the key check.
. scripts/serve-lib.sh
KEYS="$(mktemp)"
KEY="schemathesis-$(python3 -c 'import secrets; print(secrets.token_hex(16))')"
echo "schemathesis $KEY" >"$KEYS"
start_server --api-keys-file "$KEYS" --workers 2 --max-running 1 --queue-capacity 8
trap 'stop_server; rm -f "$KEYS"' EXIT

# Positive and negative data from every phase: examples (the documented example job), coverage, fuzzing,
# and stateful (links from POST /v1/jobs to its job). `--max-examples` bounds every operation, including
# POST /v1/jobs and /v1/evaluate, which validate and compute (only the example job is valid and it is
# small); a request that hangs fails at --request-timeout. A fixed seed makes a CI run reproducible; the
# run takes about 20 s on 2 cores. Schemathesis keeps a crash cache in .schemathesis/ (git-ignored).
status=0
"$VENV/bin/schemathesis" run openapi/openapi.json \
  --url "http://$ADDR" \
  --header "Authorization: Bearer $KEY" \
  --checks not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance,response_headers_conformance \
  --phases examples,coverage,fuzzing,stateful \
  --max-examples "$EXAMPLES" \
  --seed "$SEED" \
  --generation-database none \
  --request-timeout 60 \
  --workers 2 \
  --no-color \
  || status=$?
if [ "$status" != 0 ]; then
  echo "--- server log (tail) ---" >&2
  tail -n 50 "$SERVE_DIR/server.log" >&2
  exit "$status"
fi
echo "schemathesis: OK"
