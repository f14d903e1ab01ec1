#!/usr/bin/env bash
# Runs a cargo-fuzz target for SECONDS and prints libFuzzer's final
# statistics (executions, rate, corpus, any crash):
#
#   bash bench/fuzz.sh flash_image 600           # core/fuzz
#   bash bench/fuzz.sh flash_image_resealed 600  # core/fuzz
#   bash bench/fuzz.sh png_frame 600             # firmware-sim/fuzz
#   bash bench/fuzz.sh text_readers 600          # host-trainer/fuzz
#   bash bench/fuzz.sh config_overlay 600        # host-trainer/fuzz
#   bash bench/fuzz.sh checkpoint 600            # host-trainer/fuzz
#
# The target is looked up in each crate's fuzz/ folder. Needs the nightly
# toolchain and `cargo install cargo-fuzz`. New inputs go to a temporary
# corpus seeded from CRATE/fuzz/corpus/TARGET (the committed seeds stay as
# they are); a crash is written to CRATE/fuzz/artifacts/TARGET/.
set -euo pipefail
target=$1
seconds=${2:-60}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
crate=""
for c in core firmware-sim host-trainer; do
    [ -f "$root/$c/fuzz/fuzz_targets/$target.rs" ] && crate=$c
done
[ -n "$crate" ] || { echo "fuzz.sh: no fuzz target $target in core/fuzz, firmware-sim/fuzz or host-trainer/fuzz" >&2; exit 2; }
cd "$root/$crate"
cargo +nightly fuzz run "$target" "$work" "fuzz/corpus/$target" -- \
    -max_total_time="$seconds" -max_len=65536 -print_final_stats=1 2>&1 |
    grep -E "^(stat::|Done|==|SUMMARY|artifact_prefix|Test unit written)|panicked|ERROR" || true
