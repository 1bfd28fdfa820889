#!/usr/bin/env bash
# The training and held-out sets of the shipped students (models/README.md):
#   TRAIN training sequences of 240 frames (seeds and rooms 1..TRAIN, the four conditions in turn)
#   TEST held-out sequences of 60 frames (seeds and rooms 101..100+TEST, the conditions in turn):
#   other rooms, other trajectories, never trained on.
#   training/scripts/make_synthetic_sets.sh BINARY OUT [TRAIN=16] [TEST=8] [SCENE=standard]
#   SCENE is `synth --scene`: `standard`, or `varied` (clutter, close walks, arms; docs/dataset.md),
#   written with the same folder names, seeds and rooms under OUT.
set -euo pipefail
bin=${1:?fisheye-depth binary}; out=${2:?output folder}; train=${3:-16}; test=${4:-8}
scene=${5:-standard}
conditions=(normal low-light over-exposed textureless)
write_set() {  # folder frames seed condition
    [ -f "$1/mav0/cam0/data.csv" ] && return 0   # already written (the output is deterministic)
    "$bin" synth --out "$1" --frames "$2" --seed "$3" --room "$3" --condition "$4" --scene "$scene" >/dev/null
}
for ((i = 0; i < train; i++)); do
    seed=$((i + 1)); c=${conditions[$((i % 4))]}
    write_set "$out/train/s$seed-$c" 240 $seed $c
done
for ((i = 0; i < test; i++)); do
    seed=$((i + 101)); c=${conditions[$((i % 4))]}
    write_set "$out/test/s$seed-$c" 60 $seed $c
done
