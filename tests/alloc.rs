//! The corrector's steady state allocates nothing per frame on the CPU backend, and nothing
//! frame-sized on the GPU backend (wgpu keeps a few small bookkeeping allocations per submission).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use nalgebra::Matrix3;
use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::geometry::{Camera, Distortion, Reading};
use plumbline::gpu::BackendChoice;
use plumbline::image::{Image, PixelFormat};

/// Largest single allocation allowed per GPU frame in the steady state, bytes.
const GPU_MAX_ALLOCATION: usize = 64 << 10;

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
            LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn frames_allocations(backend: BackendChoice) -> Option<(usize, usize)> {
    let cam = Camera::new(
        640,
        480,
        560.0,
        560.0,
        320.0,
        240.0,
        Distortion::Division { lambda: -0.2 },
    )
    .expect("camera");
    let r_ic = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    let options = CorrectorOptions {
        backend,
        ..CorrectorOptions::default()
    };
    let mut corrector = match Corrector::new(cam, r_ic, options) {
        Ok(c) => c,
        Err(e) if std::env::var_os("PLUMBLINE_REQUIRE_GPU").is_none() => {
            eprintln!("skipping: {e}");
            return None;
        }
        Err(e) => panic!("{e}"),
    };
    let frame = Image::new(640, 480, PixelFormat::Rgb8);
    let mut out = Image::new(0, 0, PixelFormat::Rgb8);
    let readings: Vec<Reading> = (0..4)
        .map(|i| Reading::new(1.0 + i as f64, -2.0).expect("reading"))
        .collect();
    // Warm up: buffers, pipelines, thread pool.
    for r in &readings[..2] {
        corrector
            .correct_into(&frame, r, &mut out)
            .expect("warm-up");
    }
    COUNT.store(0, Ordering::SeqCst);
    LARGEST.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    for r in &readings[2..] {
        corrector.correct_into(&frame, r, &mut out).expect("frame");
    }
    COUNTING.store(false, Ordering::SeqCst);
    Some((
        COUNT.load(Ordering::SeqCst) / 2,
        LARGEST.load(Ordering::SeqCst),
    ))
}

#[test]
fn steady_state_allocations() {
    // One test so the counters are not shared between threads.
    let (count, _) = frames_allocations(BackendChoice::Cpu).expect("cpu");
    assert_eq!(
        count, 0,
        "the CPU backend allocated {count} times per frame"
    );
    if let Some((count, largest)) = frames_allocations(BackendChoice::Gpu) {
        eprintln!("GPU backend: {count} small allocations per frame, largest {largest} bytes");
        assert!(
            largest <= GPU_MAX_ALLOCATION,
            "a {largest}-byte allocation per frame"
        );
    }
}
