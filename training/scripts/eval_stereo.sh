#!/usr/bin/env bash
# Metric depth from the stereo partner (docs/stereo.md): held-out stereo rooms of the example rig
# (configs/glasses.toml; seeds and rooms 101..104, one per condition, 60 frames), `infer
# --partner cam1`, then `eval` median-scaled and with `--scaling none`, and per sequence the
# median of truth / prediction.
#   training/scripts/eval_stereo.sh BINARY OUT [infer options, e.g. --model M.onnx]
# CONFIG=other.toml runs infer with that config (the same rig, e.g. other [stereo] settings); the
# sequences are always rendered with configs/glasses.toml. SEEDS="105 106 107 108" renders and
# scores other rooms instead (the validation rooms settings are chosen on; seed i gets condition
# (i - 101) mod 4), so that the held-out rooms 101..104 only report.
set -euo pipefail
bin=${1:?fisheye-depth binary}; out=${2:?output}; shift 2
repo=$(cd "$(dirname "$0")/../.." && pwd)
config=${CONFIG:-$repo/configs/glasses.toml}
conds=(normal low-light over-exposed textureless)
pairs=()
for i in ${SEEDS:-101 102 103 104}; do
  c=${conds[$(((i - 101) % 4))]}
  seq=$out/data/s$i-$c
  [ -f "$seq/dataset.toml" ] || "$bin" synth --config "$repo/configs/glasses.toml" --stereo \
    --out "$seq" --frames 60 --seed "$i" --room "$i" --condition "$c" > /dev/null 2>&1
  rm -rf "$out/pred/s$i-$c"
  "$bin" infer --config "$config" --source "$seq" --partner cam1 \
    --out "$out/pred/s$i-$c" --save depth "$@" > /dev/null 2>&1
  pairs+=(--pred "$out/pred/s$i-$c" --gt "$seq")
done
"$bin" eval "${pairs[@]}" --json "$out/median.json" > "$out/median.txt"
"$bin" eval "${pairs[@]}" --scaling none --json "$out/metric.json" > "$out/metric.txt"
python3 - "$out" <<'PY'
import json, sys, pathlib
out = pathlib.Path(sys.argv[1])
median, metric = (json.loads((out / f).read_text()) for f in ("median.json", "metric.json"))
print(f"abs_rel median-scaled {median['abs_rel']:.4f}, metric {metric['abs_rel']:.4f} "
      f"({metric['abs_rel'] / median['abs_rel']:.3f}x); truth / prediction median "
      f"{metric['scale_ratio_median']:.4f}, std {metric['scale_ratio_std']:.4f}")
for name, c in metric["conditions"].items():
    print(f"  {name}: metric {c['abs_rel']:.4f} / median-scaled {median['conditions'][name]['abs_rel']:.4f}, "
          f"truth / prediction {c['scale_ratio_median']:.4f}")
PY
