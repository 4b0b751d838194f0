#!/usr/bin/env bash
# permap on a real GPU: prints the adapter, runs the GPU-vs-CPU equivalence checks and the standard
# benchmark on that GPU (and on this machine's CPU), and writes everything into RESULTS_DIR.
#
#   scripts/gpu-check.sh RESULTS_DIR
#
# Works on a machine with the NVIDIA driver, no network and possibly no Vulkan loader:
# - the loader (libvulkan1, libegl1, libglvnd0 and kin) is unpacked from the .deb files in the
#   ignored folder .gl/ when the system has none (scripts/prepare-gpu-bundle.sh fetches them);
# - Vulkan is pointed at the NVIDIA driver's ICD file when no ICD is found;
# - with cargo present it builds in release; without, it runs the release binaries that
#   scripts/prepare-gpu-bundle.sh put in .gl/bin/.
# Everything is bounded so that the whole script ends inside 8 minutes.
set -uo pipefail

RESULTS=${1:?usage: scripts/gpu-check.sh RESULTS_DIR}
mkdir -p "$RESULTS"
RESULTS=$(cd "$RESULTS" && pwd)
cd "$(dirname "$0")/.."
exec > >(tee "$RESULTS/gpu-check.log") 2>&1
START=$(date +%s)
DEADLINE=$(( START + 465 ))   # the whole script stays inside 8 minutes
status=0
step() { echo; echo "=== $* ($(( $(date +%s) - START )) s)"; }
# The time a step may take: its own cap, or what is left before the deadline if that is less.
left() { local rest=$(( DEADLINE - $(date +%s) )); [ "$rest" -lt "$1" ] && echo $(( rest > 1 ? rest : 1 )) || echo "$1"; }

step "machine"
uname -a
nproc
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv || echo "nvidia-smi not found"

step "Vulkan loader"
if ldconfig -p 2>/dev/null | grep 'libvulkan.so.1' >/dev/null; then
    echo "system loader found"
elif compgen -G ".gl/*.deb" >/dev/null; then
    if [ "$(id -u)" -eq 0 ]; then
        for f in .gl/*.deb; do dpkg -x "$f" /; done
        ldconfig
    else
        # Not root: unpack beside the tree and point the dynamic loader there.
        mkdir -p .gl/root
        for f in .gl/*.deb; do dpkg -x "$f" .gl/root; done
        export LD_LIBRARY_PATH="$PWD/.gl/root/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    fi
    if ldconfig -p | grep 'libvulkan.so.1' >/dev/null || [ -e .gl/root/usr/lib/x86_64-linux-gnu/libvulkan.so.1 ]; then
        echo "loader unpacked from .gl/"
    else
        echo "FAIL: no libvulkan.so.1 after unpacking .gl/"; exit 1
    fi
else
    echo "FAIL: no Vulkan loader on this system and no .gl/*.deb to unpack (run scripts/prepare-gpu-bundle.sh first)"
    exit 1
fi

step "Vulkan ICD"
icd_found=""
for d in /etc/vulkan/icd.d /usr/share/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
    compgen -G "$d/nvidia*.json" >/dev/null && icd_found=$d
done
if [ -n "${VK_DRIVER_FILES:-}${VK_ICD_FILENAMES:-}" ]; then
    echo "using VK_DRIVER_FILES=${VK_DRIVER_FILES:-} VK_ICD_FILENAMES=${VK_ICD_FILENAMES:-}"
elif [ -n "$icd_found" ]; then
    echo "NVIDIA ICD in $icd_found"
else
    for f in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.x86_64.json /usr/local/nvidia/icd.d/nvidia_icd.json; do
        if [ -f "$f" ]; then export VK_DRIVER_FILES=$f; echo "pointing Vulkan at $f"; break; fi
    done
    [ -z "${VK_DRIVER_FILES:-}" ] && echo "WARNING: no NVIDIA ICD file found; wgpu may only see a software adapter"
fi
for f in /usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json; do
    [ -f "$f" ] && [ -z "${__EGL_VENDOR_LIBRARY_FILENAMES:-}" ] && export __EGL_VENDOR_LIBRARY_FILENAMES=$f
done

step "binaries"
if command -v cargo >/dev/null; then
    timeout "$(left 240)" cargo build --release --bins || { echo "FAIL: release build"; exit 1; }
    BIN=target/release/permap
    TESTS=""
    for t in gpu_equivalence splitting culling visibility; do
        exe=$(timeout "$(left 240)" cargo test --release --no-run --test "$t" --message-format=json 2>/dev/null \
            | grep -o "\"executable\":\"[^\"]*/deps/$t-[^\"]*\"" | tail -1 | cut -d'"' -f4)
        if [ -n "$exe" ]; then TESTS="$TESTS $exe"; else echo "FAIL: no test binary for $t"; status=1; fi
    done
else
    echo "no cargo: using the prebuilt release binaries in .gl/bin/"
    BIN=.gl/bin/permap
    TESTS=""
    for t in gpu_equivalence splitting culling visibility; do
        if [ -x ".gl/bin/$t" ]; then TESTS="$TESTS .gl/bin/$t"; else echo "FAIL: no .gl/bin/$t"; status=1; fi
    done
fi
[ -x "$BIN" ] || { echo "FAIL: no permap binary at $BIN"; exit 1; }

step "adapters"
timeout "$(left 30)" "$BIN" info || status=1

step "equivalence tests on the GPU (PERMAP_REQUIRE_GPU=1, real adapter preferred)"
for t in $TESTS; do
    echo "--- $t"
    PERMAP_REQUIRE_GPU=1 PERMAP_TEST_REAL_GPU=1 timeout "$(left 90)" "$t" --test-threads=1 || status=1
done

step "permap verify --backend gpu (32 scenes: every dimension, profile and ablation)"
timeout "$(left 60)" "$BIN" verify --backend gpu --scenes 32 --seed 1 || status=1

step "permap bench (GPU, fast CPU and reference paths)"
timeout "$(left 170)" "$BIN" bench --json "$RESULTS/bench.json" --repeats 5 || status=1

step "permap bench, the maps workload (10^6 candidates, 10 targets, K = 8)"
timeout "$(left 60)" "$BIN" bench --workloads maps-psi,maps-utility --sizes 1000000 --repeats 5 --paths cpu,gpu \
    --json "$RESULTS/bench-maps.json" || status=1

step "done, status $status"
exit $status
