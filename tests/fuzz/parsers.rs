//! A budgeted mutation fuzzer per file parser of the library: camera, calibration, observations,
//! readings and homography files, OpenCV calibrations (with the division fit `import-camera` makes
//! of them) and image decoding.
//!
//! Each case starts from a valid seed (the project's own files and files the library writes) and
//! stacks one to four mutations (bit flips, interesting bytes, inserted, deleted and duplicated
//! ranges, whole lines duplicated, deleted or swapped, numbers swapped for NaN, 1e309, -0 or huge
//! integers, truncation, splices from other seeds, integers over binary headers). Each parse must
//! return: a panic is a failure, so is an error message that is empty, spans several lines or does
//! not name its file, and so is a value that breaks what the parser promises (a camera that does not
//! validate, a non-finite homography, a decoded image whose buffer does not match its size).
//! One case in eight goes through the file-reading function on the raw (possibly non-UTF-8) bytes.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use plumbline::image::{encode_image, read_image, Image, PixelFormat};
use plumbline::intrinsics::opencv::{fit_division, opencv_from_str, read_opencv};
use plumbline::io::{self, ReadingsOptions};
use plumbline::solve::{calibrate, SolverOptions};
use plumbline::synth::{self, Rng, SceneOptions};

use super::{
    below, case_rng, chance, env_number, excerpt, failures_dir, mutate, panic_message, pick,
    replay, seed, shape,
};
use crate::util::TempDir;

/// Seconds all parser fuzzers share in a normal test run.
const DEFAULT_SECONDS: f64 = 20.0;
/// A single case running longer than this is a hang: the test binary reports it and exits.
const HANG_SECONDS: u64 = 60;
/// Distinct failures shown per target.
const MAX_SHOWN: usize = 12;

/// What a parse gave: `Ok(())` or its error message; `Err` from the check is a broken promise.
type Outcome = Result<(), String>;

/// One parser under fuzz.
struct Target {
    name: &'static str,
    /// Share of the budget (the shares of all targets add up to 1).
    share: f64,
    /// Text-aware mutations.
    text: bool,
    /// The file name parse errors must mention.
    file: &'static str,
    seeds: Vec<Vec<u8>>,
    /// Parses the bytes (as text, or from the file at the path when one is given); `Ok(outcome)`,
    /// or `Err` naming the broken promise.
    parse: fn(&[u8], Option<&Path>) -> Result<Outcome, String>,
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn asset(rel: &str) -> Vec<u8> {
    std::fs::read(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn lossy(data: &[u8]) -> String {
    String::from_utf8_lossy(data).into_owned()
}

/// `Ok(())`, or the error's message.
fn outcome<T>(r: plumbline::Result<T>) -> (Option<T>, Outcome) {
    match r {
        Ok(v) => (Some(v), Ok(())),
        Err(e) => (None, Err(e.to_string())),
    }
}

fn camera_seeds() -> Vec<Vec<u8>> {
    let mut seeds = vec![asset("assets/scene/camera.json")];
    for cam in [synth::system1_camera(true), synth::street_camera()] {
        seeds.push(io::json_text(&io::camera_to_json(&cam)));
    }
    seeds.push(
        br#"{"width": 640, "height": 480, "fx": 536.07, "fy": 536.02, "cx": 342.37, "cy": 235.54,
  "distortion": {"model": "none"}, "rms_reprojection_px": 0.21,
  "std": {"fx": 0.7, "lambda": 0.0017}, "comment": "\u00b0 ignored"}
"#
        .to_vec(),
    );
    seeds
}

fn parse_camera(data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    let (cam, out) = outcome(match file {
        Some(p) => io::read_camera(p),
        None => io::camera_from_str(&lossy(data), Path::new("fuzz-camera.json")),
    });
    if let Some(cam) = cam {
        cam.validate("fuzzed camera")
            .map_err(|e| format!("accepted a camera that does not validate: {e}"))?;
        let again = lossy(&io::json_text(&io::camera_to_json(&cam)));
        let back = io::camera_from_str(&again, Path::new("again.json"))
            .map_err(|e| format!("an accepted camera does not read back once written: {e}"))?;
        if !same(&io::camera_to_json(&cam), &io::camera_to_json(&back)) {
            return Err(format!(
                "camera changes on writing and reading back: {cam:?} -> {back:?}"
            ));
        }
    }
    Ok(out)
}

/// Equal JSON, numbers to a few units in the last place: serde_json (without its
/// `float_roundtrip` feature) may read a number 1 ulp away from the nearest double.
fn same(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value::*;
    match (a, b) {
        (Number(x), Number(y)) => match (x.as_f64(), y.as_f64()) {
            (Some(x), Some(y)) => {
                x == y || (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(y.abs())
            }
            _ => x == y,
        },
        (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(x, y)| same(x, y)),
        (Object(x), Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => a == b,
    }
}

/// Synthetic System 1 views, a few lines each: small seeds with every key the files have.
fn small_views() -> Vec<plumbline::solve::ImageObservation> {
    let cam = synth::system1_camera(true);
    let (mut views, _) = synth::synthetic_observations(
        &cam,
        &synth::system1_r_ic(),
        &synth::system1_readings(),
        &SceneOptions::default(),
        11,
    )
    .expect("synthetic views");
    for v in &mut views {
        v.lines.truncate(3);
    }
    views
}

fn calibration_seeds() -> Vec<Vec<u8>> {
    let cam = synth::system1_camera(true);
    let views = small_views();
    let cal = calibrate(&cam, &views, &SolverOptions::default()).expect("calibration");
    vec![
        asset("assets/scene/truth.json"),
        io::json_text(&io::calibration_to_json(&cal, &views)),
        br#"{"R_ic": [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}"#.to_vec(),
        br#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]], "covariance_rad2": [[1e-8,0,0],[0,2e-8,0],[0,0,3e-8]]}"#
            .to_vec(),
    ]
}

fn parse_calibration(data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    let (cal, out) = outcome(match file {
        Some(p) => io::read_calibration(p),
        None => io::calibration_from_str(&lossy(data), Path::new("fuzz-calib.json")),
    });
    if let Some(cal) = cal {
        let r = cal.r_ic;
        let err = (r.transpose() * r - nalgebra::Matrix3::identity()).norm();
        if !(err < 1e-9 && (r.determinant() - 1.0).abs() < 1e-9) {
            return Err(format!("accepted an R_ic that is not a rotation: {r}"));
        }
        if let Some(c) = cal.covariance_rad2 {
            if c.iter().any(|v| !v.is_finite()) {
                return Err(format!("accepted a covariance that is not finite: {c}"));
            }
        }
    }
    Ok(out)
}

fn observation_seeds() -> Vec<Vec<u8>> {
    let views = small_views();
    vec![
        io::json_text(&io::observations_to_json(&views[..4])),
        io::json_text(&io::observations_to_json(&views)),
        r#"{"images": [{"name": "a", "theta_deg": "−5°36'24\"", "phi_deg": 0.5,
  "lines": [[1, 2, 3, 400], [10.5, 20, 12, 380]]},
 {"name": "b", "theta_deg": 3, "phi_deg": "-1°2'", "lines": []}]}
"#
        .as_bytes()
        .to_vec(),
    ]
}

fn parse_observations(data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    let (views, out) = outcome(match file {
        Some(p) => io::read_observations(p),
        None => io::observations_from_str(&lossy(data), Path::new("fuzz-obs.json")),
    });
    if let Some(views) = views {
        for v in &views {
            let r = v.reading;
            if !(r.theta_deg.is_finite() && r.phi_deg.is_finite())
                || v.lines.iter().flatten().any(|x| !x.is_finite())
            {
                return Err(format!("accepted a view with a non-finite number: {v:?}"));
            }
        }
        let again = lossy(&io::json_text(&io::observations_to_json(&views)));
        let back = io::observations_from_str(&again, Path::new("again.json"))
            .map_err(|e| format!("accepted observations do not read back once written: {e}"))?;
        if !same(
            &io::observations_to_json(&views),
            &io::observations_to_json(&back),
        ) {
            return Err("observations change on writing and reading back".into());
        }
    }
    Ok(out)
}

fn readings_seeds() -> Vec<Vec<u8>> {
    vec![
        asset("tests/data/table3a.csv"),
        asset("tests/data/table3b.csv"),
        asset("tests/data/table3a_counts.csv"),
        asset("assets/scene/readings.csv"),
        "\u{feff}# comment\nImage , Theta, PHI\n\"a, b.png\",−1°2'3″,0.5\nc/d.jpg,1,-2\n"
            .as_bytes()
            .to_vec(),
    ]
}

fn parse_readings(data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    // In degrees and in counts: every error must be one line; Ok when either reads.
    let mut first_err = None;
    for options in [
        ReadingsOptions::default(),
        ReadingsOptions {
            degrees_per_count: Some(1.0 / 3600.0),
        },
    ] {
        let (rows, out) = outcome(match file {
            Some(p) => io::read_readings(p, &options),
            None => io::readings_from_str(&lossy(data), Path::new("fuzz-readings.csv"), &options),
        });
        let Some(rows) = rows else {
            if let Err(m) = out {
                one_line(&m, "fuzz-readings.csv")?;
                first_err.get_or_insert(m);
            }
            continue;
        };
        for row in &rows {
            let r = row.reading;
            if !(r.theta_deg.is_finite() && r.phi_deg.is_finite()) || row.image.is_empty() {
                return Err(format!("accepted a row that is not a reading: {row:?}"));
            }
        }
        return Ok(Ok(()));
    }
    Ok(Err(first_err.unwrap_or_default()))
}

fn homography_seeds() -> Vec<Vec<u8>> {
    vec![
        io::json_text(&serde_json::json!({
            "H": [[1.0132, -0.0211, 4.75], [0.0198, 0.9987, -12.5], [1.2e-5, -3.4e-6, 1.0]]
        })),
        br#"{"H": [[1,0,0],[0,1,0],[0,0,1]], "note": "identity"}"#.to_vec(),
    ]
}

fn parse_homography(data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    let (h, out) = outcome(match file {
        Some(p) => io::read_homography(p),
        None => io::homography_from_str(&lossy(data), Path::new("fuzz-h.json")),
    });
    if let Some(h) = h {
        if h.iter().any(|v| !v.is_finite()) {
            return Err(format!("accepted a homography that is not finite: {h}"));
        }
    }
    Ok(out)
}

fn opencv_seeds() -> Vec<Vec<u8>> {
    vec![
        asset("assets/opencv/left.yml"),
        asset("assets/opencv/left.json"),
        asset("assets/opencv/opencv_fisheye.yml"),
        asset("assets/opencv/opencv_rational.yml"),
        br#"{"image_size": [640, 480],
 "camera_matrix": [[536.07, 0, 342.37], [0, 536.02, 235.54], [0, 0, 1]],
 "distortion_coefficients": [-0.265, -0.0467, 0.0018, -0.0003, 0.25]}
"#
        .to_vec(),
        b"%YAML:1.0\nimage_width: 1024\nimage_height: 768\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1100., 0., 515.3, 0., 1100., 381.7, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 8\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0.001, 0.002, 0.0, 0.0 ]\n"
            .to_vec(),
    ]
}

fn parse_opencv(data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    let (cal, out) = outcome(match file {
        Some(p) => read_opencv(p),
        None => opencv_from_str(&lossy(data), Path::new("fuzz-opencv.yml")),
    });
    let Some(cal) = cal else { return Ok(out) };
    // The rest of `import-camera`: the division fit. Its errors name no file (it is given none).
    match fit_division(&cal) {
        Ok((cam, d)) => {
            cam.validate("fitted camera").map_err(|e| {
                format!("the division fit gave a camera that does not validate: {e}")
            })?;
            if d.max_px.is_nan() {
                return Err("the fit's disagreement is NaN".into());
            }
            Ok(Ok(()))
        }
        Err(e) => {
            let m = e.to_string();
            if m.is_empty() || m.contains('\n') {
                return Err(format!("the division fit's error is not one line: {m:?}"));
            }
            Ok(Ok(()))
        }
    }
}

/// A small test card: gradients, a few edges and some noise, so JPEG has something to code.
pub(super) fn card(format: PixelFormat, width: u32, height: u32) -> Image {
    let mut img = Image::new(width, height, format);
    let channels = format.channels();
    let wide = format.bytes_per_channel() == 2;
    let mut rng = Rng::new(u64::from(width * 31 + height));
    for y in 0..height {
        for x in 0..width {
            for c in 0..channels {
                let edge = if (x / 7 + y / 5 + c) % 2 == 0 {
                    0.8
                } else {
                    0.1
                };
                let v = (edge + 0.1 * (x as f64 / width as f64) + 0.05 * rng.uniform()).min(1.0);
                let i = ((y * width + x) * channels + c) as usize;
                if wide {
                    let s = ((v * 65535.0) as u16).to_le_bytes();
                    img.data[2 * i..2 * i + 2].copy_from_slice(&s);
                } else {
                    img.data[i] = (v * 255.0) as u8;
                }
            }
        }
    }
    img
}

fn image_seeds() -> Vec<Vec<u8>> {
    use PixelFormat::*;
    let kinds: [(PixelFormat, &str); 14] = [
        (Gray8, "png"),
        (GrayAlpha8, "png"),
        (Rgb8, "png"),
        (Rgba8, "png"),
        (Gray16, "png"),
        (Rgba16, "png"),
        (Gray8, "jpg"),
        (Rgb8, "jpg"),
        (Gray8, "tif"),
        (Rgb16, "tif"),
        (Rgba8, "tif"),
        (Gray8, "pgm"),
        (Rgb8, "ppm"),
        (Gray16, "pgm"),
    ];
    let mut seeds: Vec<Vec<u8>> = kinds
        .iter()
        .enumerate()
        .map(|(i, (f, ext))| {
            let img = card(*f, 40 + i as u32, 30);
            encode_image(&img, Path::new(&format!("seed.{ext}"))).expect("encode seed")
        })
        .collect();
    seeds.push(asset("assets/chessboard/left01.jpg"));
    seeds.push(asset("assets/photos/building.jpg"));
    seeds
}

fn parse_image(_data: &[u8], file: Option<&Path>) -> Result<Outcome, String> {
    let path = file.expect("images are read from files");
    let (img, out) = outcome(read_image(path));
    if let Some(img) = img {
        let expect =
            img.width as usize * img.height as usize * img.format.bytes_per_pixel() as usize;
        if img.width == 0 || img.height == 0 || img.data.len() != expect {
            return Err(format!(
                "decoded {}x{} {} with {} bytes of samples",
                img.width,
                img.height,
                img.format.name(),
                img.data.len()
            ));
        }
        if img.pixels() <= 1 << 20 {
            encode_image(&img, Path::new("again.png"))
                .map_err(|e| format!("a decoded image cannot be encoded again: {e}"))?;
        }
    }
    Ok(out)
}

fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "camera",
            share: 0.09,
            text: true,
            file: "fuzz-camera.json",
            seeds: camera_seeds(),
            parse: parse_camera,
        },
        Target {
            name: "calibration",
            share: 0.09,
            text: true,
            file: "fuzz-calib.json",
            seeds: calibration_seeds(),
            parse: parse_calibration,
        },
        Target {
            name: "observations",
            share: 0.12,
            text: true,
            file: "fuzz-obs.json",
            seeds: observation_seeds(),
            parse: parse_observations,
        },
        Target {
            name: "readings",
            share: 0.12,
            text: true,
            file: "fuzz-readings.csv",
            seeds: readings_seeds(),
            parse: parse_readings,
        },
        Target {
            name: "homography",
            share: 0.07,
            text: true,
            file: "fuzz-h.json",
            seeds: homography_seeds(),
            parse: parse_homography,
        },
        Target {
            name: "opencv",
            share: 0.11,
            text: true,
            file: "fuzz-opencv.yml",
            seeds: opencv_seeds(),
            parse: parse_opencv,
        },
        Target {
            name: "image",
            share: 0.40,
            text: false,
            file: "fuzz-image",
            seeds: image_seeds(),
            parse: parse_image,
        },
    ]
}

/// One failing case.
struct Failure {
    kind: String,
    case: u64,
    input: PathBuf,
    excerpt: String,
}

/// What a target's fuzzing found.
#[derive(Default)]
struct Tally {
    cases: u64,
    ok: u64,
    err: u64,
    slowest: (Duration, u64),
    /// Distinct failures by shape, each with its first case and a count.
    failures: Vec<(String, Failure, u64)>,
}

impl Tally {
    fn fail(&mut self, target: &Target, case: u64, data: &[u8], kind: String) {
        let key = shape(&kind);
        if let Some(f) = self.failures.iter_mut().find(|f| f.0 == key) {
            f.2 += 1;
            return;
        }
        let input = failures_dir().join(format!("{}-{:x}-{case}.bin", target.name, seed()));
        let _ = std::fs::write(&input, data);
        let failure = Failure {
            kind,
            case,
            input,
            excerpt: excerpt(data, 240),
        };
        self.failures.push((key, failure, 1));
    }
}

/// Builds case `n`: a seed, mutated `0` (the first cases: each seed as it is) to 4 times; and
/// whether it goes through a file.
fn build_case(target: &Target, n: u64) -> (Vec<u8>, bool) {
    if (n as usize) < target.seeds.len() {
        return (target.seeds[n as usize].clone(), target.name == "image");
    }
    let mut rng = case_rng(seed(), target.name, n);
    let mut data = pick(&mut rng, &target.seeds).clone();
    for _ in 0..1 + below(&mut rng, 4) {
        mutate(&mut rng, &mut data, &target.seeds, target.text);
    }
    let via_file = target.name == "image" || chance(&mut rng, 0.125);
    (data, via_file)
}

/// Runs case `n`; records its outcome in `tally`.
fn run_case(target: &Target, n: u64, scratch: &Path, tally: &mut Tally) {
    let (data, via_file) = build_case(target, n);
    let path = scratch.join(target.file);
    if via_file {
        std::fs::write(&path, &data).expect("write the case");
    }
    let started = Instant::now();
    let result = catch_unwind(AssertUnwindSafe(|| {
        (target.parse)(&data, via_file.then_some(path.as_path()))
    }));
    let took = started.elapsed();
    if took > tally.slowest.0 {
        tally.slowest = (took, n);
    }
    tally.cases += 1;
    match result {
        Err(payload) => tally.fail(
            target,
            n,
            &data,
            format!("panic: {}", panic_message(&*payload)),
        ),
        Ok(Err(broken)) => tally.fail(target, n, &data, broken),
        Ok(Ok(Ok(()))) => tally.ok += 1,
        Ok(Ok(Err(message))) => {
            tally.err += 1;
            if (n as usize) < target.seeds.len() {
                tally.fail(
                    target,
                    n,
                    &data,
                    format!("a valid seed is refused: {message}"),
                );
            } else if let Err(broken) = one_line(&message, target.file) {
                tally.fail(target, n, &data, broken);
            }
        }
    }
}

/// An error message must be one line that names its file.
fn one_line(message: &str, file: &str) -> Result<(), String> {
    if message.trim().is_empty() || message.contains('\n') {
        Err(format!("error not on one line: {message:?}"))
    } else if !message.contains(file) {
        Err(format!("error does not name the file: {message}"))
    } else {
        Ok(())
    }
}

/// Reports a case that runs past [`HANG_SECONDS`] and ends the test binary: a hang cannot be
/// caught in process, and waiting for it would stall the whole run.
fn watchdog(name: &'static str, current: Arc<Mutex<(Instant, u64)>>, done: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        while !done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(500));
            let (since, n) = *current.lock().unwrap_or_else(|e| e.into_inner());
            if since.elapsed() > Duration::from_secs(HANG_SECONDS) && !done.load(Ordering::Relaxed)
            {
                eprintln!(
                    "fuzz {name}: case {n} (PLUMBLINE_FUZZ_SEED={:#x} PLUMBLINE_FUZZ_CASE={name}:{n}) has run {HANG_SECONDS} s: a hang",
                    seed()
                );
                std::process::exit(3);
            }
        }
    });
}

/// Fuzzes one target for its share of the budget, then asserts it found nothing.
fn fuzz(name: &str) {
    let target = targets()
        .into_iter()
        .find(|t| t.name == name)
        .expect("a target of that name");
    let budget = env_number("PLUMBLINE_FUZZ_SECONDS", DEFAULT_SECONDS) * target.share;
    let scratch = TempDir::new(&format!("fuzz-{name}"));
    let mut tally = Tally::default();
    let started = Instant::now();
    let current = Arc::new(Mutex::new((Instant::now(), 0u64)));
    let done = Arc::new(AtomicBool::new(false));
    watchdog(target.name, current.clone(), done.clone());
    let only = replay(name);
    let cases: Box<dyn Iterator<Item = u64>> = match only {
        Some(Some(n)) => Box::new(std::iter::once(n)),
        Some(None) => Box::new(std::iter::empty()),
        None => Box::new(0..),
    };
    for n in cases {
        if only.is_none()
            && n >= target.seeds.len() as u64
            && started.elapsed().as_secs_f64() > budget
        {
            break;
        }
        *current.lock().unwrap_or_else(|e| e.into_inner()) = (Instant::now(), n);
        run_case(&target, n, scratch.path(), &mut tally);
    }
    done.store(true, Ordering::Relaxed);
    report(&target, &tally, started.elapsed(), budget);
}

fn report(target: &Target, tally: &Tally, took: Duration, budget: f64) {
    let found: u64 = tally.failures.iter().map(|f| f.2).sum();
    eprintln!(
        "fuzz {}: seed {:#x}, budget {budget:.1} s: {} cases in {:.1} s ({} Ok, {} Err), slowest case {} ({:.0} ms); {found} failing in {} kind(s)",
        target.name,
        seed(),
        tally.cases,
        took.as_secs_f64(),
        tally.ok,
        tally.err,
        tally.slowest.1,
        tally.slowest.0.as_secs_f64() * 1e3,
        tally.failures.len(),
    );
    if tally.failures.is_empty() {
        return;
    }
    let mut text = String::new();
    for (_, f, count) in tally.failures.iter().take(MAX_SHOWN) {
        text.push_str(&format!(
            "\n- {} ({count} case(s)); first: PLUMBLINE_FUZZ_SEED={:#x} PLUMBLINE_FUZZ_CASE={}:{}, input kept in {} : {}",
            f.kind,
            seed(),
            target.name,
            f.case,
            f.input.display(),
            f.excerpt
        ));
    }
    panic!(
        "fuzz {}: {found} failing case(s) of {} in {} kind(s):{text}",
        target.name,
        tally.cases,
        tally.failures.len()
    );
}

#[test]
fn fuzz_camera_parser() {
    fuzz("camera");
}

#[test]
fn fuzz_calibration_parser() {
    fuzz("calibration");
}

#[test]
fn fuzz_observations_parser() {
    fuzz("observations");
}

#[test]
fn fuzz_readings_parser() {
    fuzz("readings");
}

#[test]
fn fuzz_homography_parser() {
    fuzz("homography");
}

#[test]
fn fuzz_opencv_import() {
    fuzz("opencv");
}

#[test]
fn fuzz_image_decoding() {
    fuzz("image");
}

/// A prefix of a valid image, cut anywhere from a tenth to nine tenths of its length, has lost
/// pixels: decoding must refuse it, not fill the rest with grey or black.
#[test]
fn truncated_images_are_refused() {
    let dir = TempDir::new("fuzz-truncated");
    let mut accepted = Vec::new();
    let mut tried = 0;
    for (i, data) in image_seeds().iter().enumerate() {
        for tenth in 1..10 {
            let cut = data.len() * tenth / 10;
            let path = dir.join(&format!("seed{i}-cut{cut}"));
            std::fs::write(&path, &data[..cut]).expect("write");
            tried += 1;
            let r = catch_unwind(AssertUnwindSafe(|| read_image(&path)));
            match r {
                Err(p) => accepted.push(format!(
                    "seed {i} cut at {cut}/{}: panic {}",
                    data.len(),
                    panic_message(&*p)
                )),
                Ok(Ok(img)) => accepted.push(format!(
                    "seed {i} ({}) cut at {cut} of {} bytes: decoded as {}x{} {}",
                    kind_of(data),
                    data.len(),
                    img.width,
                    img.height,
                    img.format.name()
                )),
                Ok(Err(_)) => {}
            }
        }
    }
    eprintln!(
        "fuzz truncated images: {tried} prefixes of {} seeds, {} accepted",
        image_seeds().len(),
        accepted.len()
    );
    assert!(
        accepted.is_empty(),
        "{} of {tried} truncated images accepted:\n{}",
        accepted.len(),
        accepted.join("\n")
    );
}

/// The format of an image file, from its first bytes.
fn kind_of(data: &[u8]) -> &'static str {
    match data {
        [0x89, b'P', b'N', b'G', ..] => "PNG",
        [0xff, 0xd8, ..] => "JPEG",
        [b'I', b'I', ..] | [b'M', b'M', ..] => "TIFF",
        [b'P', ..] => "PNM",
        _ => "?",
    }
}
