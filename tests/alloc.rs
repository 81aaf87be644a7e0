//! The corrector's steady state allocates nothing per frame on the CPU backend, and nothing
//! frame-sized on the GPU backend (wgpu keeps a few small bookkeeping allocations per submission);
//! writing a PNG or a 16-bit PNM holds no frame-sized buffer either (rows are compressed, samples
//! turned big-endian, as they are written).
//!
//! The counting allocator below is the global allocator of the whole test binary, whose other tests
//! run at the same time on threads of their own (and on rayon's global pool, which they share). So
//! only threads marked in `MEASURED` count: the threads of a rayon pool this test builds for itself.
//! The measurement runs inside that pool (`ThreadPool::install`), and the CPU backend splits each
//! frame over the current rayon pool, so the thread that calls the corrector and every rayon worker
//! that warps rows for it are counted, as when the counter saw every thread of a binary holding only
//! this test, and no other test's allocation can reach the counts. (The GPU backend submits and polls
//! on the calling thread; the Vulkan driver's own threads allocate with the C allocator, never here.)
//! Were the corrector ever to run its work on threads it starts itself, this test would have to mark
//! those too.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use nalgebra::Matrix3;
use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::geometry::{Camera, Distortion, Reading};
use plumbline::image::{Image, PixelFormat};
use plumbline::BackendChoice;

/// Largest single allocation allowed per GPU frame in the steady state, bytes.
const GPU_MAX_ALLOCATION: usize = 64 << 10;
/// Largest single allocation allowed while a PNG or 16-bit PNM is written, bytes: the PNG stream
/// writer's `IDAT` buffer (1 MiB), its rows and the compressor's tables, the PNM writer's 256 KiB
/// of swapped samples, against frames of 4 to 15 MB.
const WRITE_MAX_ALLOCATION: usize = 2 << 20;

struct Counting;
/// Set while the measured frames run.
static COUNTING: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations count: set on the threads of [`measured_pool`] only.
    static MEASURED: Cell<bool> = const { Cell::new(false) };
}

/// Whether the current thread counts. A const-initialised `Cell` has no destructor, so reading it
/// never allocates; `try_with` answers `false` on a thread whose locals are being torn down.
fn measured_thread() -> bool {
    MEASURED.try_with(Cell::get).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) && measured_thread() {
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

/// A rayon pool whose threads count, as many as rayon's global pool would have.
fn measured_pool() -> rayon::ThreadPool {
    let pool = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("alloc-measured-{i}"))
        .start_handler(|_| MEASURED.with(|m| m.set(true)))
        .build()
        .expect("thread pool");
    // Every worker is marked before it takes any work.
    assert!(
        pool.broadcast(|_| measured_thread()).into_iter().all(|m| m),
        "a worker of the measured pool does not count"
    );
    pool
}

fn frames_allocations(backend: BackendChoice) -> Option<(usize, usize)> {
    assert!(measured_thread(), "runs inside the measured pool");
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

/// The largest single allocation while 16-bit RGB and 8-bit RGBA frames are written as PNG files
/// and 16-bit gray and RGB ones as PGM and PPM (16-bit samples are swapped to the formats'
/// big-endian order on the way).
fn write_largest() -> usize {
    assert!(measured_thread(), "runs inside the measured pool");
    let dir = std::env::temp_dir().join(format!("plumbline-alloc-png-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("folder");
    let kinds = [
        (PixelFormat::Rgb16, "png"),
        (PixelFormat::Rgba8, "png"),
        (PixelFormat::Gray16, "pgm"),
        (PixelFormat::Rgb16, "ppm"),
    ];
    let frames: Vec<Image> = kinds
        .iter()
        .map(|&(format, _)| {
            let mut img = Image::new(1600, 1200, format);
            for (i, v) in img.data.iter_mut().enumerate() {
                *v = (i * 7 % 251) as u8;
            }
            img
        })
        .collect();
    let paths: Vec<_> = kinds
        .iter()
        .enumerate()
        .map(|(i, (_, ext))| dir.join(format!("f{i}.{ext}")))
        .collect();
    LARGEST.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    for (img, path) in frames.iter().zip(&paths) {
        plumbline::image::write_image(img, path).expect("write");
    }
    COUNTING.store(false, Ordering::SeqCst);
    let largest = LARGEST.load(Ordering::SeqCst);
    for (img, path) in frames.iter().zip(&paths) {
        let back = plumbline::image::read_image(path).expect("read back");
        assert!(&back == img, "{} read back differs", img.format.name());
    }
    let _ = std::fs::remove_dir_all(&dir);
    largest
}

#[test]
fn steady_state_allocations() {
    // One test: both backends share the counters, measured one after the other.
    let pool = measured_pool();
    let (count, _) = pool
        .install(|| frames_allocations(BackendChoice::Cpu))
        .expect("cpu");
    assert_eq!(
        count, 0,
        "the CPU backend allocated {count} times per frame"
    );
    if let Some((count, largest)) = pool.install(|| frames_allocations(BackendChoice::Gpu)) {
        eprintln!("GPU backend: {count} small allocations per frame, largest {largest} bytes");
        assert!(
            largest <= GPU_MAX_ALLOCATION,
            "a {largest}-byte allocation per frame"
        );
    }
    let largest = pool.install(write_largest);
    eprintln!("writing PNG and 16-bit PNM: largest allocation {largest} bytes");
    assert!(
        largest <= WRITE_MAX_ALLOCATION,
        "writing a frame took a {largest}-byte allocation"
    );
}
