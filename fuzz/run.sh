#!/usr/bin/env bash
# Runs every fuzz target (or the ones named) under libFuzzer for a given time, then merges what
# each found into its committed corpus (a smallest set that adds coverage), and prints one table row
# per target: executions, exec/s, corpus sizes, peak RSS, findings.
#
#   fuzz/run.sh [--seconds 600] [--parallel 2] [--work DIR] [target ...]
#
# Needs nightly Rust and cargo-fuzz. Builds without a sanitizer (the project's code has no
# `unsafe`; libFuzzer still catches panics, overflows with debug assertions on, hangs and RSS
# above 2 GiB). Writes DIR/<target>/ (the new corpus), DIR/<target>.log and DIR/results.md.
set -euo pipefail
cd "$(dirname "$0")"

seconds=600
parallel=2
work=""
targets=()
while (($#)); do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --parallel) parallel="$2"; shift 2 ;;
        --work) work="$2"; shift 2 ;;
        -*) echo "usage: $0 [--seconds N] [--parallel N] [--work DIR] [target ...]" >&2; exit 2 ;;
        *) targets+=("$1"); shift ;;
    esac
done
work="${work:-$(mktemp -d /tmp/fisheye-depth-fuzz.XXXXXX)}"
mkdir -p "$work"
if ((${#targets[@]} == 0)); then
    mapfile -t targets < <(cargo +nightly fuzz list)
fi

build_flags=(--sanitizer none --debug-assertions)
cargo +nightly fuzz build "${build_flags[@]}"
binaries="target/x86_64-unknown-linux-gnu/release"

run_one() {
    local target="$1"
    mkdir -p "$work/$target" "artifacts/$target"
    # -timeout: one input over 10 s is a hang; -rss_limit_mb: over 2 GiB is a finding.
    "$binaries/$target" "$work/$target" "corpus/$target" \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        -artifact_prefix="artifacts/$target/" >"$work/$target.log" 2>&1 || true
}

running=0
for target in "${targets[@]}"; do
    echo "fuzz: $target for $seconds s"
    run_one "$target" &
    running=$((running + 1))
    if ((running >= parallel)); then
        wait -n || true
        running=$((running - 1))
    fi
done
wait

final_stat() { awk -v key="stat::$2:" '$1 == key {print $2}' "$work/$1.log"; }
{
    echo "| Target | Duration | Executions | exec/s | Corpus entries (seeds -> after merge) | Peak RSS | Findings |"
    echo "|---|---|---|---|---|---|---|"
    for target in "${targets[@]}"; do
        seeds=$(find "corpus/$target" -type f | wc -l)
        # Add to the committed corpus a smallest set of the new inputs that covers what they add.
        "$binaries/$target" -set_cover_merge=1 "corpus/$target" "$work/$target" \
            >>"$work/$target.log" 2>&1 || true
        merged=$(find "corpus/$target" -type f | wc -l)
        findings=$(find "artifacts/$target" -type f | wc -l)
        echo "| \`$target\` | $seconds s | $(final_stat "$target" number_of_executed_units) |" \
            "$(final_stat "$target" average_exec_per_sec) | $seeds -> $merged |" \
            "$(final_stat "$target" peak_rss_mb) MB | $findings |"
    done
} | tee "$work/results.md"
echo "fuzz: logs and the new corpora in $work"
