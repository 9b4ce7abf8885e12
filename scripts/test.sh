#!/usr/bin/env bash
# The whole test suite, from a fresh Debian bookworm machine: installs what it needs (lavapipe,
# Vulkan loader + validation layers, glslang, the Python readers used as independent checks),
# then runs formatting, lints, the Rust tests (GPU tests on lavapipe) and the Python cross-checks.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" = 0 ]; then
  bash .ci/install-system.sh
elif ! command -v glslangValidator >/dev/null || ! ldconfig -p | grep -q libvulkan.so.1; then
  echo "run as root once (or: sudo bash .ci/install-system.sh) to install lavapipe and glslang" >&2
  exit 1
fi

export FIBLET_VALIDATION=1   # any Vulkan validation message fails the GPU tests
# where cargo builds (bindings/python is its own workspace: pointed at the same dir to share it)
tgt=${CARGO_TARGET_DIR:-$PWD/target}
cargo fmt --all -- --check
cargo fmt --manifest-path bindings/python/Cargo.toml -- --check
cargo clippy --workspace --all-targets -- -D warnings
# the Python extension is its own workspace (no libpython needed to check it)
CARGO_TARGET_DIR="$tgt" cargo clippy --manifest-path bindings/python/Cargo.toml --all-targets -- -D warnings
cargo test --workspace

if [ -f tests/crosscheck/requirements.txt ]; then
  venv=${FIBLET_VENV:-target/crosscheck-venv}
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
  "$venv/bin/pip" install -q -r tests/crosscheck/requirements.txt
  cargo build --release -p fiblet-cli
  "$venv/bin/python" tests/crosscheck/check_written.py target/crosscheck --fiblet "$tgt/release/fiblet"
fi

# The Python bindings: a fresh venv, one `pip install ./bindings/python` (maturin, the build
# backend, builds the release extension into the shared target dir), then pytest against
# nibabel, trx-python, DIPY, the CLI's reports and lavapipe.
pyvenv=target/bindings-venv
rm -rf "$pyvenv"
python3 -m venv "$pyvenv"
"$pyvenv/bin/pip" install -q -r bindings/python/requirements-test.txt
CARGO_TARGET_DIR="$tgt" "$pyvenv/bin/pip" install -q ./bindings/python
cargo build --release -p fiblet-cli
py="$PWD/$pyvenv/bin/python"
(cd bindings/python/tests && CI=${CI:-1} FIBLET_BIN="$tgt/release/fiblet" \
  "$py" -m pytest -q -p no:cacheprovider .)
