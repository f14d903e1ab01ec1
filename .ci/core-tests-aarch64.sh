#!/usr/bin/env bash
# The core's tests (bit identity of every kernel with the reference, the nets,
# the pipeline, the flash image) built for aarch64 Linux and run under
# qemu-aarch64.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
# The portable backend's instantiation of the bit-identity tests is skipped
# here, where it is not the backend that runs: its pooling and upsampling
# are the NEON backend's (tested by `aarch64_neon`), and its convolution is
# plain f32 arithmetic, tested on x86-64 and run by the Cortex-M7 firmware.
cargo test -p dpvo-core --target aarch64-unknown-linux-gnu "$@" -- --skip portable::
