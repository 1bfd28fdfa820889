#!/usr/bin/env bash
# The content student (models/README.md, "Training for content"), resumable: run it again and it
# continues from its last checkpoint (network, optimizer, step, sampler, augmentation state).
#   training/scripts/train_content.sh INIT DATA RUNS [STEPS=2400] [NAME=r18-320x192-content] [TRAIN-ARGS...]
# INIT: the student to start from (an ONNX file such as models/student-r18-320x192.onnx, or a
# checkpoint). DATA: a folder with train/ and test/ as make_synthetic_sets.sh writes them; every
# DATA*/train/* folder next to it is trained on (e.g. DATA-std and DATA-varied), every
# DATA*/test/* folder scores the learning curve (or the globs in EVAL, separated by spaces).
# TRAIN-ARGS go to fisheye_distill.train after the defaults (a later flag wins), e.g. the second
# stage of the shipped student: `--no-decay --seed 1`. BN=restore trains an ONNX INIT's BatchNorm
# live (`--restore-bn`, statistics measured on the training frames) instead of frozen.
set -euo pipefail
init=$(realpath "${1:?student to start from}"); data=${2:?data prefix}; runs=${3:?runs folder}
case $data in /*) ;; *) data=$PWD/$data ;; esac
runs=$(realpath -m "$runs")
cd "$(dirname "$0")/.."
steps=${4:-2400}; name=${5:-r18-320x192-content}
shift $(($# < 5 ? $# : 5))
eval_args=()
for glob in ${EVAL:-"$data*/test/*"}; do eval_args+=(--eval-data "$glob"); done
py=${PYTHON:-$HOME/.cache/fisheye-depth/venv/bin/python}
threads=${THREADS:-2}
case ${BN:-freeze} in
    freeze) bn=--freeze-bn ;;
    restore) bn=--restore-bn ;;
    *) echo "BN must be freeze or restore, found ${BN}" >&2; exit 2 ;;
esac
"$py" -m fisheye_distill.train --data "$data*/train/*" "${eval_args[@]}" \
    --threads "$threads" --batch 4 --save-every 25 --log-every 10 --resume \
    --out "$runs/$name" --steps "$steps" --width 320 --height 192 --frame-offset 6 \
    --init "$init" "$bn" --no-ord --distill-weight 1.0 --gradient-weight 1.0 \
    --decay-period $((steps / 6)) --augment --loss-scales 0 --lr 1e-4 \
    --eval-every 250 --eval-frames-every 15 --channels-last "$@"
