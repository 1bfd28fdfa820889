#!/usr/bin/env bash
# The ablation of models/README.md (the paper's Table 2 variants, plus the paper's PoseNet against
# the dataset's poses), at equal steps: each variant fine-tunes the same 160x96 stage-1
# checkpoint at 320x192 for STEPS steps (t +- 6, batch 4, Adam 1.5e-4, no learning-rate drop),
# and is scored on the held-out set at the end (ABL/<variant>/curve.jsonl).
#   training/scripts/ablation.sh DATA INIT.pt ABL [STEPS=200]
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:?data folder of make_synthetic_sets.sh}; init=${2:?stage-1 checkpoint}
abl=${3:?output folder}; steps=${4:-200}
py=${PYTHON:-$HOME/.cache/fisheye-depth/venv/bin/python}
common=(--data "$data/train/*" --eval-data "$data/test/*" --threads "${THREADS:-2}" --batch 4
        --width 320 --height 192 --frame-offset 6 --lr 1.5e-4 --lr-drop-at 1 --steps "$steps"
        --eval-every "$steps" --save-every 50 --resume --init "$init")
run() {
    name=$1; shift
    "$py" -m fisheye_distill.train "${common[@]}" --out "$abl/$name" "$@" > "$abl/$name.log" 2>&1
}
mkdir -p "$abl"
run no-distill --no-sid --no-ord
run sid-ord-const --no-decay --distill-weight 0.3
run sid-decay --no-ord --distill-weight 0.3
run sid-ord-decay --distill-weight 0.3
run sid-ord-decay-posenet --distill-weight 0.3 --poses posenet
