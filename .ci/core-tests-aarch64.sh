#!/usr/bin/env bash
# The core's tests (bit identity of every kernel with the reference, the nets,
# the pipeline, the flash image) built for aarch64 Linux and run under
# qemu-aarch64.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
cargo test -p dpvo-core --target aarch64-unknown-linux-gnu "$@"
