#!/usr/bin/env bash
# The real-GPU check (issue 16): one short script for a lent device machine. It prints the adapters,
# the warp's per-stage times on a 12 MP RGB8 frame (upload, kernel, readback; the image layout and the
# staging path discrete GPUs use), the detection stages on a rendered 12 MP gray view, and the frames
# per second of a 12 MP stream end to end (one frame at a time and through `correct_stream`, whose
# upload of frame n+1 overlaps frame n). Criterion benches are left out for the time they take.
#
# A device machine is bare and reaches no registry, so the binaries are built here and travel:
#
#     bash benches/device_check.sh prepare     # here: release build, stripped copies in .device/bin,
#                                              # the Vulkan loader's package in .gl (both git-ignored)
#     run(command="bash benches/device_check.sh", carry=[".device", ".gl"], timeout_s=420)
#
# On the device (`run`, the default) it unpacks the loader, points Vulkan at the NVIDIA driver where
# the loader finds none, and runs the carried binaries (about 3 minutes); the log is also written to
# $OUT/device_check.log when $OUT is set. On a machine with Rust and no carried binaries it builds them.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.device/bin
PROGRAMS=(plumbline examples/warp_timing examples/detect_timing examples/stream_fps)

build() {
    cargo build --release --bin plumbline --example warp_timing --example detect_timing \
        --example stream_fps
    mkdir -p "$BIN"
    for p in "${PROGRAMS[@]}"; do
        strip -o "$BIN/$(basename "$p")" "target/release/$p"
    done
}

prepare() {
    build
    for ignored in /.device/ /.gl/; do
        grep -qxF "$ignored" .git/info/exclude 2>/dev/null || echo "$ignored" >>.git/info/exclude
    done
    if ! ls .gl/libvulkan1_*.deb >/dev/null 2>&1; then
        mkdir -p .gl /tmp/amd64/partial
        local o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64)
        apt-get "${o[@]}" update -qq
        (cd .gl && apt-get "${o[@]}" download libvulkan1)
    fi
    du -sh "$BIN" .gl
    echo 'ready: run(command="bash benches/device_check.sh", carry=[".device", ".gl"], timeout_s=420)'
}

check() {
    if ls .gl/*.deb >/dev/null 2>&1; then
        for f in .gl/*.deb; do dpkg -x "$f" /; done
        ldconfig
    fi
    local icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
    if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ] && ! ls /usr/share/vulkan/icd.d/nvidia* \
        /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
        export VK_DRIVER_FILES=$icd
    fi
    export PLUMBLINE_REQUIRE_GPU=1 XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg}
    mkdir -p "$XDG_RUNTIME_DIR"
    [ -x "$BIN/warp_timing" ] || build
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || true
    "$BIN/plumbline" devices
    timeout 120 "$BIN/warp_timing"
    timeout 120 "$BIN/warp_timing" --gpu-only --staged
    RUNS=5 timeout 300 "$BIN/detect_timing"
    timeout 300 "$BIN/stream_fps" 30
}

case "${1:-run}" in
prepare) prepare ;;
run)
    if [ -n "${OUT:-}" ]; then
        check 2>&1 | tee "$OUT/device_check.log"
    else
        check
    fi
    ;;
*)
    echo "usage: bash benches/device_check.sh [prepare|run]" >&2
    exit 2
    ;;
esac
