#!/usr/bin/env bash
# The core and every dependency it links must reference no heap allocator:
# build it for the Cortex-M7 target without LTO (real object code, not
# bitcode) and look for undefined allocator symbols in all its rlibs.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -p dpvo-core --target thumbv7em-none-eabihf
dir="${CARGO_TARGET_DIR:-target}/thumbv7em-none-eabihf/debug/deps"
defined=$(nm "$dir"/libdpvo_core-*.rlib 2>/dev/null | grep -c ' T ' || true)
if [ "${defined:-0}" -eq 0 ]; then
  echo "check-no-alloc: nm read no symbols from the core's rlib; cannot check" >&2
  exit 1
fi
hits=$(nm -A "$dir"/*.rlib 2>/dev/null | grep -E ' U .*(__rust_alloc|__rust_dealloc|__rust_realloc|__rg_alloc|__rdl_alloc|__rust_alloc_error_handler)' || true)
if [ -n "$hits" ]; then
  echo "check-no-alloc: allocator symbols referenced:" >&2
  echo "$hits" >&2
  exit 1
fi
echo "check-no-alloc: dpvo-core for thumbv7em-none-eabihf references no allocator ($defined functions checked)"
