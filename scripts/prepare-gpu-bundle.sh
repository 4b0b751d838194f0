#!/usr/bin/env bash
# Fills the ignored folder .gl/ for scripts/gpu-check.sh on a machine without network:
# the Vulkan loader's .deb files (amd64) and the release binaries (permap and the GPU test binaries).
#
#   scripts/prepare-gpu-bundle.sh
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p .gl/bin /tmp/amd64/partial
o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
apt-get $o update -qq
(cd .gl && apt-get $o download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)
cargo build --release --bins
cp target/release/permap .gl/bin/
for t in gpu_equivalence splitting culling visibility; do
    exe=$(cargo test --release --no-run --test "$t" --message-format=json 2>/dev/null \
        | grep -o "\"executable\":\"[^\"]*/deps/$t-[^\"]*\"" | tail -1 | cut -d'"' -f4 || true)
    [ -n "$exe" ] || { echo "no test binary for $t (cargo test --release --no-run --test $t failed?)" >&2; exit 1; }
    cp "$exe" ".gl/bin/$t"
done
strip .gl/bin/* 2>/dev/null || true
du -sh .gl
