#!/usr/bin/env bash
# The student through three lenses (docs/lenses.md, "What it buys"): the held-out standard rooms
# (seeds and rooms 101..108, the four conditions, 60 frames each) rendered through
# configs/tum-vi-512.toml and configs/fisheye-150-640x480.toml, `infer` with lens resampling on
# and off, `eval --depth-kind range --max-angle-deg 80`; the training lens from STD_TEST.
#   training/scripts/eval_lenses.sh BINARY MODEL.onnx STD_TEST OUT
# STD_TEST: the held-out standard set (make_synthetic_sets.sh's DATA/test). Writes
# OUT/<lens>-<on|off>/eval.json and prints one line each; the predictions are deleted unless
# KEEP_PREDICTIONS is set (about 0.5 GB per run).
set -euo pipefail
bin=${1:?fisheye-depth binary}; model=${2:?model}; std=${3:?held-out standard set}; out=${4:?output}
repo=$(cd "$(dirname "$0")/../.." && pwd)
conds=(normal low-light over-exposed textureless)
mkdir -p "$out"
for lens in tum-vi-512 fisheye-150-640x480; do
  for i in $(seq 101 108); do
    c=${conds[$(( (i - 101) % 4 ))]}
    seq=$out/data-$lens/s$i-$c
    [ -f "$seq/dataset.toml" ] && continue
    "$bin" synth --config "$repo/configs/$lens.toml" --out "$seq" --frames 60 --seed "$i" \
      --room "$i" --condition "$c" > /dev/null 2>&1
  done
done
for spec in synthetic:$std tum-vi-512:$out/data-tum-vi-512 fisheye-150-640x480:$out/data-fisheye-150-640x480; do
  lens=${spec%%:*}; data=${spec#*:}
  for mode in on off; do
    [ "$lens" = synthetic ] && [ "$mode" = off ] && continue
    flag=true; [ "$mode" = off ] && flag=false
    run=$out/$lens-$mode; rm -rf "$run"; mkdir -p "$run"
    sed "s|^path = .*|path = \"$model\"|; s|^lens-resampling = .*||; s|^\[model\]|[model]\nlens-resampling = $flag|" \
      "$repo/configs/$lens.toml" > "$run/config.toml"
    pairs=()
    for seq in "$data"/*/; do
      s=$(basename "$seq")
      "$bin" infer --config "$run/config.toml" --source "$seq" --out "$run/pred/$s" --save depth \
        > /dev/null 2> "$run/$s.log" || { cat "$run/$s.log" >&2; exit 1; }
      pairs+=(--pred "$run/pred/$s" --gt "$seq")
    done
    "$bin" eval "${pairs[@]}" --depth-kind range --max-angle-deg 80 --json "$run/eval.json" > "$run/eval.txt"
    python3 -c "
import json, sys
r = json.load(open(sys.argv[1]))
print(sys.argv[2], sys.argv[3], 'abs_rel', round(r['abs_rel'], 4), 'coverage', round(r['coverage'], 3),
      'furniture', round(r['classes']['furniture']['abs_rel'], 4))" "$run/eval.json" "$lens" "$mode"
    [ -n "${KEEP_PREDICTIONS:-}" ] || rm -rf "$run/pred"
  done
done
