#!/usr/bin/env bash
# The training and held-out sets of models/student-r18-synthetic.onnx: 8 training sequences of
# 240 frames (seeds and rooms 1..8, the four conditions twice) and 4 held-out sequences of 60
# frames (seeds and rooms 101..104, one per condition): other rooms, other trajectories.
#   training/scripts/make_synthetic_sets.sh BINARY OUT
set -euo pipefail
bin=${1:?fisheye-depth binary}; out=${2:?output folder}
conditions=(normal low-light over-exposed textureless)
for i in 0 1 2 3 4 5 6 7; do
    seed=$((i + 1)); c=${conditions[$((i % 4))]}
    "$bin" synth --out "$out/train/s$seed-$c" --frames 240 --seed $seed --room $seed --condition $c
done
for i in 0 1 2 3; do
    seed=$((i + 101)); c=${conditions[$i]}
    "$bin" synth --out "$out/test/s$seed-$c" --frames 60 --seed $seed --room $seed --condition $c
done
