#!/usr/bin/env bash
# Regenerates the results table of docs/performance.md: the criterion benchmarks (their medians) and the
# wall time of the whole method from the command line, on this machine, at this commit. Run it on an
# otherwise idle machine; it rewrites only what lies between the two markers of docs/performance.md.
#
#   scripts/docs-performance.sh            # criterion's default timing (about 10 minutes of benchmarks)
#   QUICK=1 scripts/docs-performance.sh    # 1 s warm-up, 3 s measurement per benchmark
set -euo pipefail
cd "$(dirname "$0")/.."
doc=docs/performance.md
criterion_args=()
if [ -n "${QUICK:-}" ]; then criterion_args=(--warm-up-time 1 --measurement-time 3); fi

cargo build --release --locked --bin taskplace
cargo bench --locked --bench core --bench solve -- "${criterion_args[@]}"

# The median of RUNS wall times of a command, in seconds.
median_wall() {
    local runs=$1; shift
    for _ in $(seq "$runs"); do
        local t0 t1
        t0=$(date +%s.%N)
        "$@" > /dev/null 2>&1
        t1=$(date +%s.%N)
        awk -v a="$t0" -v b="$t1" 'BEGIN {print b - a}'
    done | sort -g | awk '{a[NR]=$1} END {printf "%.3f", a[int((NR+1)/2)]}'
}
bin=target/release/taskplace
solve3=$(median_wall 7 "$bin" solve examples/experiment3.json)
solve3_1=$(RAYON_NUM_THREADS=1 median_wall 7 "$bin" solve examples/experiment3.json)
experiments=$(median_wall 3 "$bin" experiments)

cpu=$(grep -m1 'model name' /proc/cpuinfo | sed 's/.*: //')
table=$(mktemp)
{
    timing="criterion's default timing"
    if [ -n "${QUICK:-}" ]; then timing="criterion with 1 s warm-up and 3 s measurement (QUICK=1)"; fi
    echo "Machine: $(nproc) cores, $cpu; commit $(git rev-parse --short HEAD); $(date -u +%Y-%m-%d); $timing."
    echo
    echo "| benchmark | median |"
    echo "|---|---|"
    python3 - <<'PY'
import json, pathlib
rows = []
for est in sorted(pathlib.Path("target/criterion").glob("**/new/estimates.json")):
    meta = json.loads((est.parent / "benchmark.json").read_text())
    ns = json.loads(est.read_text())["median"]["point_estimate"]
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3), ("ns", 1.0)):
        if ns >= scale or unit == "ns":
            rows.append((meta["full_id"], f"{ns / scale:.3g} {unit}"))
            break
for name, value in rows:
    print(f"| `{name}` | {value} |")
PY
    echo "| \`taskplace solve examples/experiment3.json\`, wall, median of 7 | ${solve3} s |"
    echo "| the same, \`RAYON_NUM_THREADS=1\` | ${solve3_1} s |"
    echo "| \`taskplace experiments\`, wall, median of 3 | ${experiments} s |"
} > "$table"

python3 - "$doc" "$table" <<'PY'
import sys
doc, table = sys.argv[1], open(sys.argv[2]).read().rstrip("\n")
text = open(doc).read()
begin, end = "<!-- results:begin -->", "<!-- results:end -->"
head, rest = text.split(begin, 1)
_, tail = rest.split(end, 1)
open(doc, "w").write(f"{head}{begin}\n{table}\n{end}{tail}")
PY
rm -f "$table"
echo "wrote $doc"
