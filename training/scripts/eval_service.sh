#!/usr/bin/env bash
# Scores a student the way the service runs it: `fisheye-depth infer` (the runner's resize,
# contract and backend) over every held-out sequence, then `fisheye-depth eval` over all of them.
#   training/scripts/eval_service.sh BINARY DATA OUT --config C.toml [infer options...]
#   training/scripts/eval_service.sh BINARY DATA OUT --pred ROOT   (ROOT/<sequence>/depth/*.npy,
#       e.g. `python -m fisheye_distill.evaluate --constant --every 1 --pred-out ROOT`)
# Writes OUT/eval.json (the report, per condition included).
set -euo pipefail
bin=${1:?fisheye-depth binary}; data=${2:?data folder of make_synthetic_sets.sh}; out=${3:?output}
shift 3
mode=${1:?--config C.toml or --pred ROOT}; shift
pairs=()
for seq in "$data"/test/*/; do
    name=$(basename "$seq")
    if [ "$mode" = --config ]; then
        config=${1:?config}
        "$bin" infer --config "$config" --source "$seq" --out "$out/pred/$name" --save depth \
            "${@:2}" >/dev/null 2>"$out.$name.log" || { cat "$out.$name.log" >&2; exit 1; }
        rm -f "$out.$name.log"
        pairs+=(--pred "$out/pred/$name" --gt "$seq")
    else
        pairs+=(--pred "${1:?prediction root}/$name" --gt "$seq")
    fi
done
mkdir -p "$out"
# z-depth on every pixel, as the tables of models/README.md were scored (and as
# fisheye_distill.evaluate scores); eval's own default is range (docs/eval.md).
"$bin" eval "${pairs[@]}" --depth-kind z --max-angle-deg 180 --min-depth 0 --json "$out/eval.json" >/dev/null
python3 - "$out/eval.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(json.dumps({k: r[k] for k in r if not isinstance(r[k], (dict, list))})[:600])
PY
