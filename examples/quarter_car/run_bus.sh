#!/usr/bin/env bash
# The quarter car over the bus: a router, two workers serving the numpy function (model_fn.py,
# from Python) and one serving the program (model.py, the Rust worker), and one run. Both models
# give the same bits, so the front is that of `coordinator run --direct` with either.
#   SUSPENSION_BIN  where coordinator and worker are (default: target/release of this checkout)
#   PYTHON          a python with suspension_opt installed (default: python3)
#   PORT, OUT       the router's port (default 7447) and the output folder (default out-qc-bus)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${SUSPENSION_BIN:-$here/../../target/release}
python=${PYTHON:-python3}
endpoint=tcp/127.0.0.1:${PORT:-7447}
out=${OUT:-out-qc-bus}
names=(--objectives comfort,travel --constraints grip)
pids=()
trap 'kill "${pids[@]}" 2>/dev/null; wait 2>/dev/null || true' EXIT

"$bin/coordinator" router --listen "$endpoint" &
pids+=($!)
for i in 1 2; do
    # The run's coordinator sets the bounds: the workers need only the names.
    "$python" -m suspension_opt.worker "$here/model_fn.py:quarter_car" --variables k,c "${names[@]}" \
        --connect "$endpoint" --worker-name "python-$i" &
    pids+=($!)
done
"$bin/worker" --connect "$endpoint" --threads 1 --name program --model "quarter_car=python3 $here/model.py" &
pids+=($!)

"$bin/coordinator" run --connect "$endpoint" --wait-for-router-s 30 --problem external:quarter_car \
    --variables k=10000:40000,c=500:4000 "${names[@]}" --pop 24 --generations 10 --seed 1 --out "$out"
echo "the front: $out/front.csv, plotted in $out/front.svg (the report: $out/report.md)"
