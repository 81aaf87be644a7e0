//! The Rust API's time to level one frame, the baseline of the Python package's
//! (`python/benches/bench_correct.py` runs this on the same frame file and compares):
//!
//!     correct_timing CAMERA CALIB FRAME THETA PHI BACKEND [RUNS]
//!
//! opens a `Corrector` on BACKEND (cpu, gpu, auto), reads FRAME once, then prints one JSON line with
//! the engine and the median milliseconds over RUNS (default 7, after one warm-up) of
//! `correct_into` into a reused output (`into_ms`) and of `correct` into a new image (`new_ms`).
use std::path::Path;
use std::time::Instant;

use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::geometry::Reading;
use plumbline::image::{read_image, Image};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 6 {
        return Err("usage: correct_timing CAMERA CALIB FRAME THETA PHI BACKEND [RUNS]".into());
    }
    let camera = plumbline::io::read_camera(Path::new(&args[0]))?;
    let calib = plumbline::io::read_calibration(Path::new(&args[1]))?;
    let frame = read_image(Path::new(&args[2]))?;
    let reading = Reading::new(args[3].parse()?, args[4].parse()?)?;
    let options = CorrectorOptions {
        backend: args[5].parse()?,
        ..CorrectorOptions::default()
    };
    let runs: usize = args.get(6).map(|r| r.parse()).transpose()?.unwrap_or(7);
    let mut corrector = Corrector::new(camera, calib.r_ic, options)?;
    let mut out = Image::new(0, 0, frame.format);
    corrector.correct_into(&frame, &reading, &mut out)?;
    let mut into = Vec::with_capacity(runs);
    let mut new = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        corrector.correct_into(&frame, &reading, &mut out)?;
        into.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let fresh = corrector.correct(&frame, &reading)?;
        new.push(t.elapsed().as_secs_f64() * 1e3);
        drop(fresh);
    }
    println!(
        "{{\"engine\": {:?}, \"into_ms\": {:.2}, \"new_ms\": {:.2}}}",
        corrector.engine_name(),
        median(into),
        median(new)
    );
    Ok(())
}
