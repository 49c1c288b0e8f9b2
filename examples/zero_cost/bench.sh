#!/usr/bin/env bash
# What running an external program costs per evaluation, with a model that costs nothing (a
# shell one-liner writing constant results): per candidate and with --batch, evaluated --direct,
# in the in-process mode (over Zenoh in one process), and by one worker process behind a router.
# Usage: examples/zero_cost/bench.sh [BIN_DIR] (default target/release); prints one line per case.
set -euo pipefail
bin=${1:-target/release}
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
one='printf "{\"objectives\": {\"f1\": 0, \"f2\": 0}}" > results.json'
many='i=0; printf "{\"results\": [" > results.json; while [ $i -lt "$SO_BATCH" ]; do [ $i -gt 0 ] && printf , >> results.json; printf "{\"objectives\": {\"f1\": 0, \"f2\": 0}}" >> results.json; i=$((i+1)); done; printf "]}" >> results.json'
pop=${POP:-100} generations=${GENERATIONS:-10} threads=${THREADS:-1}
problem=(--problem external:zero --variables a=0:1,b=0:1 --objectives f1,f2 --constraints none
  --pop "$pop" --generations "$generations" --threads "$threads" --quiet --no-plots)
evaluations=$((pop * generations))
time_run() { # label, command...
  local label=$1; shift
  local start end
  start=$(date +%s.%N); "$@" > /dev/null; end=$(date +%s.%N)
  awk -v l="$label" -v s="$start" -v e="$end" -v n="$evaluations" -v t="$threads" \
    'BEGIN { printf "%-40s %7.2f s  %8.3f ms/evaluation  %8.3f ms per evaluation per thread\n", l, e - s, 1000 * (e - s) / n, 1000 * t * (e - s) / n }'
}
time_run "direct, per candidate" "$bin/coordinator" run --direct "${problem[@]}" --out "$work/d1" --model "zero=sh -c '$one'"
time_run "direct, --batch" "$bin/coordinator" run --direct "${problem[@]}" --out "$work/d2" --model "zero=sh -c '$many'" --batch
time_run "in-process bus, per candidate" "$bin/coordinator" run "${problem[@]}" --out "$work/i1" --model "zero=sh -c '$one'"
time_run "in-process bus, --batch" "$bin/coordinator" run "${problem[@]}" --out "$work/i2" --model "zero=sh -c '$many'" --batch
port=$((20000 + RANDOM % 20000))
"$bin/coordinator" router --listen "tcp/127.0.0.1:$port" 2> "$work/router.log" &
sleep 1
for mode in "per candidate" "--batch"; do
  if [ "$mode" = "--batch" ]; then extra=(--batch); m=$many; else extra=(); m=$one; fi
  "$bin/worker" --connect "tcp/127.0.0.1:$port" --threads "$threads" --model "zero=sh -c '$m'" "${extra[@]}" 2> "$work/worker.log" &
  wpid=$!
  time_run "1 worker process, $mode" "$bin/coordinator" run --connect "tcp/127.0.0.1:$port" "${problem[@]}" --out "$work/b-$RANDOM"
  kill $wpid; wait $wpid 2>/dev/null || true
done
