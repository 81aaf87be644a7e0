//! Plumb-line detection on a rendered 12 MP gray street view (System 1's 4090 x 3072 camera with
//! distortion), per stage and whole, on the CPU twins and the GPU (lavapipe where no GPU exists), in
//! both vote spaces. The stages are the detector's: edges of the raw frame voting through the edge
//! map, then peaks and segments on the canvas undistorted tile by tile. Throughput is in frame pixels.
//!
//! `benches/opencv_detect_baseline.py` times OpenCV's Canny + HoughLinesP (0.1 degree) on the same
//! frame (write it with `SAVE=/tmp/street12mp.png cargo run --release --example detect_timing`).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::Matrix3;
use plumbline::detect::consensus::vanishing_consensus;
use plumbline::detect::edgemap::EdgeMap;
use plumbline::detect::gpu::GpuDetector;
use plumbline::detect::gradient::edges_cpu;
use plumbline::detect::hough::{vote_cpu_mapped, HoughParams, VoteSpace};
use plumbline::detect::segments::{dedupe, peaks, segments_along_in};
use plumbline::detect::{predicted_vanishing_point, DetectOptions, Detector, LazyCanvas};
use plumbline::gpu::GpuContext;
use plumbline::image::PixelFormat;
use plumbline::render::FacadeScene;
use plumbline::synth;
use plumbline::warp::canvas::{plan_canvas, Canvas};
use plumbline::warp::WarpMap;
use plumbline::BackendChoice;
use rayon::prelude::*;

fn bench_detect(c: &mut Criterion) {
    let cam = synth::system1_camera(true);
    let r_ic = synth::system1_r_ic();
    let reading = synth::system1_readings()[2];
    let mut scene = FacadeScene::street(7);
    scene.supersample = 2;
    let frame = scene
        .render(&cam, &r_ic, &reading, PixelFormat::Gray8, 1)
        .expect("render");
    let o = DetectOptions {
        min_length_px: 200.0,
        ..DetectOptions::default()
    };
    let (canvas, size) = plan_canvas(&cam, &Matrix3::identity(), Canvas::Fit).expect("canvas");
    let map = WarpMap::correction(&cam, &canvas, size).expect("map");
    let edge_map = EdgeMap::new(&cam, &canvas).expect("edge map");
    let (w, h) = size;
    let (rw, rh) = (cam.width, cam.height);
    let mut gate = o.gate();
    let space = VoteSpace::rho_theta(w, h, gate.band, o.theta_step_deg.to_radians() as f32, 1.0);
    // As the detector does: the raw frame's band widened by the most the map turns a gradient.
    gate.band += edge_map.band_margin(gate.band + gate.gate);
    let params = HoughParams::new(&space, &gate, rw, rh).with_map(&edge_map);
    let table = space.theta_table();
    let vp = predicted_vanishing_point(&cam, &r_ic, &reading).expect("vp");

    let mut group = c.benchmark_group("detect_4090x3072_gray8");
    group.sample_size(10);
    group.throughput(Throughput::Elements(frame.pixels() as u64));
    let vote = || {
        let edges = edges_cpu(&frame.data, rw as usize, rh as usize, &params);
        vote_cpu_mapped(
            &edges,
            &frame.data,
            &params,
            &table,
            space.cells(),
            Some(&edge_map),
        )
    };
    group.bench_function("cpu/edges+vote", |b| b.iter(vote));
    // Once per detector, not per frame: System 1's division lens undistorts in closed form.
    group.bench_function("cpu/edge map (once per detector)", |b| {
        b.iter(|| EdgeMap::new(&cam, &canvas).expect("edge map"))
    });
    let acc = vote();
    let so = o.segment_options();
    group.bench_function("cpu/peaks+segments+consensus", |b| {
        b.iter(|| {
            let found = peaks(
                &space,
                &acc,
                (o.min_length_px * o.peak_vote_fraction) as u32,
            );
            // A fresh canvas each time: making its tiles is part of the stage.
            let lazy = LazyCanvas::new(&map, frame.view()).expect("canvas");
            let segs: Vec<_> = found
                .par_iter()
                .flat_map_iter(|p| segments_along_in(&lazy, &p.line, &so))
                .collect();
            vanishing_consensus(&dedupe(segs, o.search_px), &o.agreement(), None)
        })
    });
    for (backend, name) in [(BackendChoice::Cpu, "cpu"), (BackendChoice::Gpu, "gpu")] {
        let Ok(mut det) = Detector::new(cam, o.clone(), backend) else {
            eprintln!("no GPU adapter, GPU benchmarks skipped");
            continue;
        };
        group.bench_function(format!("{name}/whole frame, rho-theta"), |b| {
            b.iter(|| det.detect(&frame, None).expect("detect"))
        });
        group.bench_function(format!("{name}/whole frame, pencil"), |b| {
            b.iter(|| det.detect(&frame, Some(vp)).expect("detect"))
        });
    }
    if let Ok(ctx) = GpuContext::new_headless() {
        eprintln!("GPU: {}", ctx.describe());
        let mut kernels = GpuDetector::new(&ctx.device, &ctx.queue).expect("kernels");
        group.bench_function("gpu/edges+vote", |b| {
            b.iter(|| {
                kernels
                    .vote_mapped(
                        &frame.data,
                        rw,
                        rh,
                        &params,
                        &table,
                        space.cells(),
                        Some(&edge_map),
                    )
                    .expect("vote")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_detect);
criterion_main!(benches);
