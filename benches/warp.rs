//! The fused undistortion + levelling warp on a 4090 x 3072 RGB8 frame with distortion (the paper's
//! System 1 camera), per stage and whole, on the CPU twin and the GPU (lavapipe where no GPU exists),
//! plus a batch of frames through the streaming API. Throughput is in output pixels.
//!
//! `benches/opencv_baseline.py` times OpenCV's two-pass pipeline on the same frame for comparison.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use plumbline::geometry::level;
use plumbline::gpu::GpuContext;
use plumbline::image::{Image, PixelFormat};
use plumbline::synth;
use plumbline::warp::gpu::GpuWarper;
use plumbline::warp::{warp_cpu_into, WarpMap};

/// Frames in the batch benchmark.
const BATCH: usize = 8;

fn frame() -> (WarpMap, Image) {
    let cam = synth::system1_camera(true);
    let reading = synth::system1_readings()[2];
    let lv = level(&cam, &synth::system1_r_ic(), &reading, None, None).expect("levelling");
    let map = WarpMap::correction(&cam, &lv.h12, (cam.width, cam.height)).expect("map");
    let mut src = Image::new(cam.width, cam.height, PixelFormat::Rgb8);
    for (i, v) in src.data.iter_mut().enumerate() {
        *v = ((i * 7) % 251) as u8;
    }
    (map, src)
}

fn bench_warp(c: &mut Criterion) {
    let (map, src) = frame();
    let pixels = src.pixels() as u64;
    let mut group = c.benchmark_group("warp_4090x3072_rgb8");
    group.sample_size(10);
    group.throughput(Throughput::Elements(pixels));
    let mut out = Image::new(0, 0, PixelFormat::Rgb8);
    group.bench_function("cpu/frame", |b| {
        b.iter(|| warp_cpu_into(&map, &src, &mut out).expect("cpu warp"))
    });

    match GpuContext::new_headless() {
        Err(e) => eprintln!("no GPU adapter, GPU benchmarks skipped: {e}"),
        Ok(ctx) => {
            eprintln!("GPU: {}", ctx.describe());
            let mut g = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
            let tile = g.plan(&map, src.format).expect("tiles")[0];
            g.warp_into(&map, &src, &mut out).expect("warm-up");
            let wait = |ctx: &GpuContext| {
                ctx.device
                    .poll(wgpu::PollType::wait_indefinitely())
                    .expect("poll");
            };
            group.bench_function("gpu/upload", |b| {
                b.iter(|| {
                    g.upload(0, &map, &src, &tile).expect("upload");
                    ctx.queue.submit([]);
                    wait(&ctx);
                })
            });
            group.bench_function("gpu/kernel", |b| {
                b.iter(|| {
                    g.dispatch(0, src.format, &map, &tile).expect("dispatch");
                    wait(&ctx);
                    g.readback(0, &mut out).expect("drain");
                })
            });
            group.bench_function("gpu/readback", |b| {
                b.iter_custom(|iters| {
                    let mut total = std::time::Duration::ZERO;
                    for _ in 0..iters {
                        g.dispatch(0, src.format, &map, &tile).expect("dispatch");
                        wait(&ctx);
                        let t = std::time::Instant::now();
                        g.readback(0, &mut out).expect("readback");
                        total += t.elapsed();
                    }
                    total
                })
            });
            group.bench_function("gpu/frame", |b| {
                b.iter(|| g.warp_into(&map, &src, &mut out).expect("gpu warp"))
            });
            group.throughput(Throughput::Elements(pixels * BATCH as u64));
            let frames: Vec<Image> = (0..BATCH).map(|_| src.clone()).collect();
            group.bench_function(format!("gpu/stream_{BATCH}_frames"), |b| {
                b.iter(|| {
                    g.warp_stream(frames.iter().map(|f| (map, f)), |_, _, _| Ok(()))
                        .expect("stream");
                })
            });
        }
    }
    group.throughput(Throughput::Elements(pixels * BATCH as u64));
    group.bench_function(format!("cpu/batch_{BATCH}_frames"), |b| {
        b.iter(|| {
            for _ in 0..BATCH {
                warp_cpu_into(&map, &src, &mut out).expect("cpu warp");
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench_warp);
criterion_main!(benches);
