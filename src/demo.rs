//! `plumbline demo`: the whole job on the project's own files, `assets/scene/` (rendered street views
//! with a known `R_ic`; regenerate them with `cargo run --release --example make_assets`).
//!
//! Detects plumb lines in the twelve calibration views (Table 3a's readings), calibrates `R_ic` from
//! them as `plumbline calibrate --images` does (two rounds: free detection, then detection about each
//! view's predicted vanishing point), levels the held-out view with the result, and reports: the error
//! against the true `R_ic`, how vertical the held-out view's true plumb lines come out (through the
//! homography used) and the lean of the lines detected in the levelled frame. Writes the camera,
//! observations, calibration, overlays, the levelled frame and `report.md` into the output folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::backend::{Backend, BackendChoice};
use crate::correct::{image_files, Corrector, CorrectorOptions};
use crate::detect::files::{
    calibrate_from_images, readings_for, write_detections, ImageCalibration,
};
use crate::detect::overlay::draw_overlay;
use crate::detect::{DetectOptions, Detector};
use crate::error::{Error, Result};
use crate::experiments::practical::{levelled_camera, lines_after};
use crate::experiments::report_dir::{ReportDir, REPORT_JSON};
use crate::geometry::rotation::{format_matrix, rotation_angle_between};
use crate::geometry::Camera;
use crate::image::{read_image, write_image, Image};
use crate::io;
use crate::render::FacadeScene;
use crate::solve::{Calibration, SolverOptions};

/// Where the demo's inputs live (override with `PLUMBLINE_ASSETS`).
pub fn assets_dir() -> PathBuf {
    std::env::var_os("PLUMBLINE_ASSETS")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("assets")
                .join("scene")
        })
}

/// What the demo did.
#[derive(Debug, Clone)]
pub struct DemoReport {
    /// Human-readable report (also written as `report.md`).
    pub text: String,
    /// Angle between the true and recovered `R_ic`, degrees.
    pub error_deg: f64,
    /// Largest lean of the held-out view's true plumb lines after levelling, as |dx| / length.
    pub worst_lean: f64,
    /// The calibration.
    pub calibration: Calibration,
    /// Files written.
    pub files: Vec<PathBuf>,
}

fn read_truth(path: &Path) -> Result<(Matrix3<f64>, Vec<u64>)> {
    let text = io::read_text(path)?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::parse(path, e.to_string()))?;
    let m = v["R_ic"]
        .as_array()
        .filter(|rows| rows.len() == 3)
        .ok_or_else(|| Error::parse(path, "R_ic must be a 3x3 array"))?;
    let mut r = Matrix3::zeros();
    for (i, row) in m.iter().enumerate() {
        for j in 0..3 {
            r[(i, j)] = row[j]
                .as_f64()
                .ok_or_else(|| Error::parse(path, format!("R_ic[{i}][{j}] must be a number")))?;
        }
    }
    let seeds = v["scene_seeds"]
        .as_array()
        .map(|a| a.iter().filter_map(|s| s.as_u64()).collect())
        .unwrap_or_default();
    Ok((r, seeds))
}

/// The experiment name the demo's `report.json` carries ([`ReportDir`]).
pub const DEMO_EXPERIMENT: &str = "demo";

/// Runs the demo on `assets` (see [`assets_dir`]), writing into `out_dir`: a new or empty folder,
/// or an earlier demo's (its `report.json` says so), never a folder of other files ([`ReportDir`]:
/// a demo written into one replaced a `report.md` or `camera.json` of the user's). The folder and
/// its [`crate::experiments::report_dir::PARTIAL_JSON`] marker are made once the assets are read,
/// before the work (a folder that cannot be written is found then, not after the calibration); a
/// failed run takes back what it wrote.
pub fn run_demo_on(assets: &Path, out_dir: &Path) -> Result<DemoReport> {
    let mut dir = match ReportDir::open(out_dir, DEMO_EXPERIMENT) {
        Err(_) if written_before_the_listing(out_dir) => {
            // A demo's folder from before `report.json`: its files are the demo's own.
            ReportDir::open_earlier(out_dir, DEMO_EXPERIMENT)
        }
        opened => opened?,
    };
    let inputs = DemoInputs::read(assets)?;
    dir.create("")?;
    match demo_into(assets, &inputs, &mut dir) {
        Ok(report) => {
            let js = serde_json::json!({
                "experiment": DEMO_EXPERIMENT,
                "files": dir.listing(),
                "error_deg": report.error_deg,
                "worst_lean": report.worst_lean,
                "R_ic": (0..3)
                    .map(|i| (0..3).map(|j| report.calibration.r_ic[(i, j)]).collect::<Vec<_>>())
                    .collect::<Vec<_>>(),
            });
            io::write_atomic(&dir.file(REPORT_JSON)?, &io::json_text(&js))?;
            dir.sweep()?;
            Ok(report)
        }
        Err(e) => {
            dir.abandon();
            Err(e)
        }
    }
}

/// The first line of the demo's `report.md`.
const REPORT_TITLE: &str = "plumbline demo: calibrate from images, then level a held-out frame";

/// Whether `out_dir` is a demo's folder written before the demo listed its files (no
/// `report.json`; its `report.md` is the demo's, and it holds only names the demo writes).
fn written_before_the_listing(out_dir: &Path) -> bool {
    const NAMES: [&str; 8] = [
        "calibration.json",
        "camera.json",
        "detections.json",
        "heldout_levelled.png",
        "heldout_levelled_overlay.png",
        "observations.json",
        "overlays",
        "report.md",
    ];
    let ours = std::fs::read_to_string(out_dir.join("report.md"))
        .is_ok_and(|t| t.starts_with(&format!("```\n{REPORT_TITLE}\n")));
    let Ok(entries) = std::fs::read_dir(out_dir) else {
        return false;
    };
    ours && !out_dir.join(REPORT_JSON).exists()
        && entries
            .flatten()
            .all(|e| NAMES.contains(&e.file_name().to_string_lossy().as_ref()))
}

/// What the demo reads from its assets, all read before anything is written.
struct DemoInputs {
    camera: Camera,
    truth: Matrix3<f64>,
    seeds: Vec<u64>,
    files: Vec<PathBuf>,
    readings: Vec<crate::geometry::Reading>,
    held_out_path: PathBuf,
    held_out_reading: crate::geometry::Reading,
}

impl DemoInputs {
    fn read(assets: &Path) -> Result<Self> {
        let camera = io::read_camera(&assets.join("camera.json"))?;
        let csv = assets.join("readings.csv");
        let rows = io::read_readings(&csv, &io::ReadingsOptions::default())?;
        let (truth, seeds) = read_truth(&assets.join("truth.json"))?;
        let files = image_files(assets)?;
        let readings = readings_for(&files, &rows, &csv)?;
        let held_out_path = assets.join("heldout").join("heldout.jpg");
        let held_out_reading = readings_for(std::slice::from_ref(&held_out_path), &rows, &csv)?[0];
        Ok(DemoInputs {
            camera,
            truth,
            seeds,
            files,
            readings,
            held_out_path,
            held_out_reading,
        })
    }
}

/// The demo's work and files, into `dir`.
fn demo_into(assets: &Path, inputs: &DemoInputs, dir: &mut ReportDir) -> Result<DemoReport> {
    let DemoInputs {
        camera,
        truth,
        ref seeds,
        ref files,
        ref readings,
        ref held_out_path,
        held_out_reading,
    } = *inputs;
    let out_dir = dir.root().to_path_buf();
    let options = DetectOptions::for_frame(camera.width, camera.height);
    let opened = Backend::open(BackendChoice::Auto)?;
    let mut detector = Detector::on(camera, options.clone(), &opened.backend)?;
    let start = std::time::Instant::now();
    let result = calibrate_from_images(
        &mut detector,
        files,
        readings,
        &SolverOptions::default(),
        |_, _, _| {},
    )?;
    let calib_s = start.elapsed().as_secs_f64();
    let cal = result.calibration.clone();
    let error_deg = rotation_angle_between(&cal.r_ic, &truth).to_degrees();

    let mut written = write_calibration_outputs(dir, &camera, &result)?;

    // Level the held-out view.
    let frame = read_image(held_out_path)?;
    let mut corrector = Corrector::on(
        camera,
        cal.r_ic,
        CorrectorOptions::default(),
        &opened.backend,
    )?;
    let t = std::time::Instant::now();
    let (levelled, h) = corrector.correct(&frame, &held_out_reading)?;
    let correct_ms = t.elapsed().as_secs_f64() * 1e3;
    let levelled_path = dir.file("heldout_levelled.png")?;
    write_image(&levelled, &levelled_path)?;
    written.push(levelled_path);

    // Its true plumb lines through the homography used.
    let scene = FacadeScene::street(seeds.last().copied().unwrap_or(200));
    let true_lines =
        scene.plumb_lines(&camera, &truth, &held_out_reading, options.min_length_px)?;
    let through_h = |x: f64, y: f64| {
        let u = camera.undistort_pixel(&Vector2::new(x, y));
        let q = h * Vector3::new(u.x, u.y, 1.0);
        Vector2::new(q.x / q.z, q.y / q.z)
    };
    let worst_lean = true_lines
        .iter()
        .map(|l| {
            let (a, b) = (through_h(l[0], l[1]), through_h(l[2], l[3]));
            (a.x - b.x).abs() / (a - b).norm()
        })
        .fold(0.0, f64::max);
    let (leans, overlay_after) = leans_after(dir, &camera, &levelled, options)?;
    let median_lean = leans.get(leans.len() / 2).copied().unwrap_or(f64::NAN);
    written.push(overlay_after);

    let mut t = String::new();
    let _ = writeln!(t, "{REPORT_TITLE}");
    let _ = writeln!(
        t,
        "  {} views {}x{} from {} (division lambda={}), readings of Table 3a; engine {}",
        files.len(),
        camera.width,
        camera.height,
        assets.display(),
        camera.distortion.lambda(),
        detector.engine_name()
    );
    let found: usize = result
        .detections
        .iter()
        .map(|d| d.detection.lines.len())
        .sum();
    let _ = writeln!(
        t,
        "  detected {found} lines, {} plumb; the solver used {}/{} ({} rejected); residual RMS {:.3} px; {:.1} s",
        cal.lines_total,
        cal.lines_used,
        cal.lines_total,
        cal.rejected.len(),
        cal.residual_rms_px,
        calib_s
    );
    let _ = writeln!(
        t,
        "  true R_ic:\n{}",
        format_matrix(&truth, "    ").trim_end()
    );
    let _ = writeln!(
        t,
        "  recovered R_ic:\n{}",
        format_matrix(&cal.r_ic, "    ").trim_end()
    );
    let _ = writeln!(t, "  {}", cal.euler_summary());
    let _ = writeln!(
        t,
        "  held-out frame levelled in {correct_ms:.0} ms ({}): its {} true plumb lines lean at most {:.1e} of their \
         length; the {} lines detected in the levelled frame lean {:.3}° (median)",
        corrector.engine_name(),
        true_lines.len(),
        worst_lean,
        leans.len(),
        median_lean
    );
    if let Some(reason) = &opened.fallback {
        let _ = writeln!(t, "  ({reason}; used the CPU backend)");
    }
    let _ = writeln!(
        t,
        "  ERROR: {error_deg:.4}° between true and recovered R_ic"
    );
    let _ = writeln!(t, "  files: {}", out_dir.display());
    let report_path = dir.file("report.md")?;
    io::write_atomic(&report_path, format!("```\n{t}```\n").as_bytes())?;
    written.push(report_path);
    Ok(DemoReport {
        text: t,
        error_deg,
        worst_lean,
        calibration: cal,
        files: written,
    })
}

/// Writes the camera, observations, detections and calibration files and one overlay per view.
fn write_calibration_outputs(
    dir: &mut ReportDir,
    camera: &Camera,
    result: &ImageCalibration,
) -> Result<Vec<PathBuf>> {
    let cam_path = dir.file("camera.json")?;
    io::write_camera(&cam_path, camera)?;
    let obs_path = dir.file("observations.json")?;
    io::write_observations(&obs_path, &result.observations)?;
    let det_path = dir.file("detections.json")?;
    write_detections(&det_path, &result.detections)?;
    let cal_path = dir.file("calibration.json")?;
    io::write_calibration(&cal_path, &result.calibration, &result.observations)?;
    let mut written = vec![cam_path, obs_path, det_path, cal_path];
    dir.create("overlays")?;
    for d in &result.detections {
        let frame = read_image(&d.path)?;
        let stem = io::file_stem_of(&d.path);
        let p = dir.file(format!("overlays/{stem}.png"))?;
        write_image(&draw_overlay(&frame, camera, &d.detection), &p)?;
        written.push(p);
    }
    Ok(written)
}

/// The leans (degrees from vertical, sorted) of the plumb lines detected in the levelled frame (no
/// distortion left; same `K`), without its empty fill; also writes their overlay and returns its path.
fn leans_after(
    dir: &mut ReportDir,
    camera: &Camera,
    levelled: &Image,
    options: DetectOptions,
) -> Result<(Vec<f64>, PathBuf)> {
    let levelled_cam = levelled_camera(camera);
    let mut after = Detector::on(levelled_cam, options, &Backend::Cpu)?;
    let (seen, kept) = lines_after(&mut after, levelled)?;
    let mut leans: Vec<f64> = kept
        .iter()
        .map(|l| ((l[2] - l[0]) / (l[3] - l[1])).atan().abs().to_degrees())
        .collect();
    leans.sort_by(f64::total_cmp);
    let overlay_after = dir.file("heldout_levelled_overlay.png")?;
    write_image(
        &draw_overlay(levelled, &levelled_cam, &seen),
        &overlay_after,
    )?;

    Ok((leans, overlay_after))
}

/// Runs the demo on the project's assets.
pub fn run_demo(out_dir: &Path) -> Result<DemoReport> {
    let assets = assets_dir();
    if !assets.join("camera.json").is_file() {
        return Err(Error::invalid(
            assets.display().to_string(),
            "holds no demo scene (camera.json); the binary looks for the assets/scene folder of \
             the checkout it was built in: set PLUMBLINE_ASSETS to a copy of assets/scene",
        ));
    }
    run_demo_on(&assets, out_dir)
}
