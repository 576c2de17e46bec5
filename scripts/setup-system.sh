#!/usr/bin/env bash
# Installs the Debian 12 packages that building, testing and running Frazil needs.
# Idempotent: it only calls apt-get when a package is missing. The Dockerfiles run
# this same script, so `make setup` is what tests their build steps.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libhdf5-dev hdf5-tools nlohmann-json3-dev libvalijson-dev
  libcli11-dev libgtest-dev
  flatbuffers-compiler libflatbuffers-dev
  openssl libssl-dev iproute2
  postgresql
  python3 python3-venv python3-dev
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#PACKAGES[@]} system packages present"
else
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The Zenoh transport is the official `zenoh` Rust crate (engine/transport): it needs
# cargo/rustc 1.88 or newer. Debian 12's own cargo (1.63) is too old, so use rustup's.
export PATH="$HOME/.cargo/bin:$PATH"
rust_ok() {
  command -v cargo >/dev/null 2>&1 || return 1
  local v
  v=$(cargo --version | awk '{print $2}')
  [ "$(printf '%s\n1.88.0\n' "$v" | sort -V | head -1)" = "1.88.0" ]
}
if ! rust_ok; then
  echo "setup: installing the Rust toolchain with rustup (cargo 1.88+ needed for zenoh)"
  if ! command -v curl >/dev/null 2>&1; then
    $SUDO apt-get install -y -qq --no-install-recommends curl ca-certificates
  fi
  curl -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal --default-toolchain stable \
    || { echo "setup: could not install Rust; install cargo 1.88+ (https://rustup.rs) and re-run" >&2; exit 1; }
fi
echo "setup: $(cargo --version)"
