#!/usr/bin/env bash
# The ablation of models/README.md (the paper's Table 2 variants, plus the paper's PoseNet against
# the dataset's poses), at equal steps and data: each variant trains a student from scratch at
# 160x96 for STEPS steps (t +- 3, batch 4, Adam 2e-4, the learning-rate drop at 80 %, the decay
# period a 24th of the run), scored on the held-out set every STEPS/3 steps
# (ABL/<variant>/curve.jsonl). Resumable: run it again and each variant continues.
#   training/scripts/ablation.sh DATA ABL [STEPS=300]
# With INIT=checkpoint.pt each variant instead fine-tunes that checkpoint at 320x192 (t +- 6,
# Adam 1.5e-4, no drop).
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:?data folder of make_synthetic_sets.sh}; abl=${2:?output folder}; steps=${3:-300}
py=${PYTHON:-$HOME/.cache/fisheye-depth/venv/bin/python}
common=(--data "$data/train/*" --eval-data "$data/test/*" --threads "${THREADS:-2}" --batch 4
        --steps "$steps" --eval-every $((steps / 3)) --save-every 50 --log-every 10 --resume)
if [ -n "${INIT:-}" ]; then
    common+=(--width 320 --height 192 --frame-offset 6 --lr 1.5e-4 --lr-drop-at 1 --init "$INIT")
else
    common+=(--width 160 --height 96 --frame-offset 3 --lr 2e-4)
fi
run() {
    name=$1; shift
    [ -f "$abl/$name/student.pt" ] && grep -q "\"step\": $steps," "$abl/$name/curve.jsonl" 2>/dev/null \
        && return 0   # finished
    "$py" -m fisheye_distill.train "${common[@]}" --out "$abl/$name" "$@" > "$abl/$name.log" 2>&1
}
mkdir -p "$abl"
run no-distill --no-sid --no-ord
run sid-ord-const --no-decay
run sid-decay --no-ord
run sid-ord-decay
run sid-ord-decay-posenet --poses posenet
