#!/usr/bin/env bash
# The real-GPU check (issue 16): one short script for a lent device machine, run from the repository
# root as `bash benches/device_check.sh` (about 3 minutes after the build). It prints the adapters,
# the warp's per-stage times on a 12 MP RGB8 frame (upload, kernel, readback; the image layout and the
# staging path discrete GPUs use), the detection stages on a rendered 12 MP gray view, and the frames
# per second of a 12 MP stream end to end (one frame at a time and through `correct_stream`, whose
# upload of frame n+1 overlaps frame n). Criterion benches are left out for the time they take.
set -euo pipefail
cd "$(dirname "$0")/.."
export PLUMBLINE_REQUIRE_GPU=1
cargo build --release --bin plumbline --example warp_timing --example detect_timing --example stream_fps
./target/release/plumbline devices
timeout 120 ./target/release/examples/warp_timing
timeout 120 ./target/release/examples/warp_timing --gpu-only --staged
RUNS=5 timeout 300 ./target/release/examples/detect_timing
timeout 300 ./target/release/examples/stream_fps 30
