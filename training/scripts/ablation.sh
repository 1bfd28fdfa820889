#!/usr/bin/env bash
# The ablation of models/README.md (the paper's Table 2), equal-length runs side by side:
# 160x96, batch 2, Adam 1e-4, the decay period shortened to 50 steps (see models/README.md).
#   training/scripts/ablation.sh DATA RUNS STEPS
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:?data folder of make_synthetic_sets.sh}; runs=${2:?runs folder}; steps=${3:-1200}
py=${PYTHON:-$HOME/.cache/fisheye-depth/venv/bin/python}
common=(--data "$data/train/*" --steps "$steps" --batch 2 --decay-period 50 --threads 1 --save-every 50)
run() {
    name=$1; shift; mkdir -p "$runs/$name"
    nice -n 5 "$py" -m fisheye_distill.train "${common[@]}" --out "$runs/$name" "$@" \
        > "$runs/$name/stdout.log" 2>&1 &
}
run no-distill --no-sid --no-ord
run sid-ord-const --no-decay --distill-weight 0.3
run sid-decay --no-ord
run sid-ord-decay
wait
