#!/usr/bin/env bash
# Every benchmark, one after the other, on a quiet machine; output to benchmarks/results-DATE.log.
# Usage: bash benchmarks/run_all.sh DATA_ROOT   (a baked dataset, e.g. runs/quick/data)
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:?usage: bash benchmarks/run_all.sh DATA_ROOT}
py=.venv/bin/python
log=benchmarks/results-$(date +%F).log
{
  echo "# $(date -Is) $(uname -n) $(nproc) cores; $(lscpu | sed -n 's/^Model name: *//p')"
  echo "## render"; $py benchmarks/bench_render.py --seconds 3
  echo "## env"; $py benchmarks/bench_env.py --data "$data" --seconds 3
  echo "## models"; $py benchmarks/bench_models.py --repeats 20
  echo "## train"; $py benchmarks/bench_train.py --data "$data" --frames 12000 --a3c-frames 3000 --workers 2
  echo "## eval"; $py benchmarks/bench_eval.py --data "$data" --split test
  echo "## bake"; $py benchmarks/bench_bake.py --scenes FloorPlan1 FloorPlan201 FloorPlan301 FloorPlan401 --size 300 --workers 2
  echo "## perception"; $py benchmarks/bench_perception.py --views 256 --threads 2
} 2>&1 | tee "$log"
