#!/usr/bin/env bash
# Runs a cargo-fuzz target of the core for SECONDS and prints libFuzzer's
# final statistics (executions, rate, corpus, any crash):
#
#   bash bench/fuzz.sh flash_image 600
#   bash bench/fuzz.sh flash_image_resealed 600
#
# Needs the nightly toolchain and `cargo install cargo-fuzz`. New inputs go
# to a temporary corpus seeded from core/fuzz/corpus/TARGET (the committed
# seeds stay as they are); a crash is written to core/fuzz/artifacts/TARGET/.
set -euo pipefail
target=$1
seconds=${2:-60}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$root/core"
cargo +nightly fuzz run "$target" "$work" "fuzz/corpus/$target" -- \
    -max_total_time="$seconds" -max_len=65536 -print_final_stats=1 2>&1 |
    grep -E "^(stat::|Done|==|SUMMARY|artifact_prefix|Test unit written)|panicked|ERROR" || true
