#!/usr/bin/env bash
# The core's tests (bit identity of every kernel with the reference, the nets,
# the pipeline, the flash image) built for aarch64 Linux and run under
# qemu-aarch64.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
# The portable backend's instantiation of the bit-identity tests is skipped
# here: its kernels are the reference's and the NEON backend's (pooling,
# upsampling), tested by the `aarch64_neon` instantiation; it runs on x86-64.
cargo test -p dpvo-core --target aarch64-unknown-linux-gnu "$@" -- --skip portable::
