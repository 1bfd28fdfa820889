#!/usr/bin/env bash
# The shipped students (models/README.md), resumable: run it again and each stage continues
# from its last checkpoint (networks, optimizer, step, sampler).
#   stage 1: 160x96 from scratch (t +- 3);   stage 2: 320x192 from stage 1's weights (t +- 6: at
#   30 fps the head moves ~13 mm a frame, and t +- 6 gives several pixels of parallax at 320x192).
#   training/scripts/train_students.sh DATA RUNS [STEPS_160=1400] [STEPS_320=800]
# DATA is what make_synthetic_sets.sh wrote; the held-out set scores the learning curves.
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:?data folder of make_synthetic_sets.sh}; runs=${2:?runs folder}
steps_160=${3:-1400}; steps_320=${4:-800}
py=${PYTHON:-$HOME/.cache/fisheye-depth/venv/bin/python}
threads=${THREADS:-2}
common=(--data "$data/train/*" --eval-data "$data/test/*" --threads "$threads" --batch 4
        --save-every 25 --log-every 10 --resume)
"$py" -m fisheye_distill.train "${common[@]}" --out "$runs/r18-160x96" --steps "$steps_160" \
    --width 160 --height 96 --lr 2e-4 --eval-every 250
"$py" -m fisheye_distill.train "${common[@]}" --out "$runs/r18-320x192" --steps "$steps_320" \
    --width 320 --height 192 --lr 1.5e-4 --frame-offset 6 --eval-every 100 --distill-weight 0.3 \
    --init "$runs/r18-160x96/student.pt"
