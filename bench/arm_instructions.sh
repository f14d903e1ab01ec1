#!/usr/bin/env bash
# Instructions per frame on ARM, counted under QEMU with the TCG plugin in
# bench/qemu-insn/ (every guest instruction executed, at translation-block
# granularity):
# - aarch64: dpvo-fw cross-built for aarch64-unknown-linux-gnu under
#   qemu-aarch64, `--kernels reference` and `--kernels optimized` (NEON);
# - Cortex-M7: firmware-sim/cortex-m7 on QEMU's mps2-an500
#   (thumbv7em-none-eabihf with the M7's FPv5), the reference kernels
#   (feature reference-kernels) and the portable backend it runs by default.
# Per frame = (count over N2 frames - count over N1) / (N2 - N1), so boot,
# image checks and the first two frames (no PoseNet yet) cancel; on aarch64
# the difference includes dpvo-fw's PNG decoding and writing of the frames.
#
#   bash bench/arm_instructions.sh DATA SEQ [IMAGE]
#
# DATA/sequences/SEQ/image_2 (or image_0) needs at least 8 frames. Needs
# qemu-user, qemu-system-arm, gcc-aarch64-linux-gnu and the rustup targets
# aarch64-unknown-linux-gnu and thumbv7em-none-eabihf (.ci/run installs them).
set -euo pipefail
data=$(realpath "$1")
seq=$2
root=$(cd "$(dirname "$0")/.." && pwd)
img=$(realpath "${3:-$root/models/tiny.dpvo}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
gcc -O2 -shared -fPIC -o "$work/libinsn.so" "$root/bench/qemu-insn/insn.c"
# count QEMU ARGS...: the instructions QEMU ran, from the plugin's last line.
count() {
    local qemu=$1
    shift
    "$qemu" -plugin "$work/libinsn.so" -d plugin "$@" 2>&1 >/dev/null | sed -n 's/.*insns \([0-9]*\).*/\1/p' | tail -1
}

cd "$root"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
CARGO_TARGET_DIR=target/aarch64-fw cargo build --release -q -p dpvo-firmware-sim --bin dpvo-fw --target aarch64-unknown-linux-gnu
fw=target/aarch64-fw/aarch64-unknown-linux-gnu/release/dpvo-fw
echo "| target | kernels | instructions per frame |"
echo "|---|---|---|"
for k in reference optimized; do
    a=$(count qemu-aarch64 -L /usr/aarch64-linux-gnu "$fw" run --flash "$img" --data "$data" --sequence "$seq" --frames 3 --kernels $k --out "$work/a")
    b=$(count qemu-aarch64 -L /usr/aarch64-linux-gnu "$fw" run --flash "$img" --data "$data" --sequence "$seq" --frames 8 --kernels $k --out "$work/b")
    echo "| aarch64 | $k | $(( (b - a) / 5 )) |"
done

# m7 FRAMES [CARGO FLAGS...]: the firmware's instruction count over FRAMES frames.
m7() {
    local frames=$1
    shift
    (cd firmware-sim/cortex-m7 && DPVO_M7_FLASH="$img" DPVO_M7_DATA="$data" DPVO_M7_SEQUENCE="$seq" DPVO_M7_FRAMES=$frames \
        CARGO_TARGET_DIR="$root/target/cortex-m7" cargo build --release -q "$@")
    cp target/cortex-m7/thumbv7em-none-eabihf/release/dpvo-fw-cortex-m7 "$work/m7.elf"
    count qemu-system-arm -M mps2-an500 -nographic -monitor none -serial none \
        -semihosting-config enable=on,target=native -kernel "$work/m7.elf"
}
a=$(m7 3 --features reference-kernels)
b=$(m7 6 --features reference-kernels)
echo "| Cortex-M7 | reference | $(( (b - a) / 3 )) |"
a=$(m7 3)
b=$(m7 6)
echo "| Cortex-M7 | optimized (portable) | $(( (b - a) / 3 )) |"
