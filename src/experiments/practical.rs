//! `plumbline evaluate` (the practical experiment, Algorithm 3, section 5.4.2) and `plumbline compare`
//! (Table 7, section 5.5), on a folder of images with their readings.
//!
//! The images (sorted by name) are split: every third one (the 3rd, 6th, ...) is held out, the others
//! (2/3) calibrate. `evaluate` calibrates from the calibration images exactly as `calibrate --images`
//! does, levels each held-out frame, lists each plumb line detected in it before and after levelling
//! with its angle to the x axis (Tables 4 and 6), detects the lines of the levelled frame afresh and
//! reports the correction error of eq. (30), `E = 1/(kN) sum |x_start - x_end|` over the lines
//! detected in the k levelled frames. `compare` levels the held-out frames with the proposed method and
//! with the three image-only baselines ([`super::baselines`]), writes each method's frames under
//! `REPORT_DIR/<method>/`, and reports each method's time and E.
//!
//! Every method's frames are undistorted in the same resampling pass as its levelling (the baselines
//! are given the camera's distortion), so the comparison isolates the levelling. Time is the method's
//! whole job on the data: the proposed method's includes detecting lines in the calibration images and
//! calibrating; a baseline's includes estimating each frame's tilt. Detecting lines in the levelled
//! frames to measure E is not counted.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use serde_json::json;

use super::baselines::{estimate_roll, roll_homography, Baseline};
use super::plot;
use super::report_dir::{ReportDir, REPORT_JSON};
use crate::backend::Backend;
use crate::correct::image_files;
use crate::detect::files::{calibrate_from_images, readings_for, ImageCalibration};
use crate::detect::overlay::draw_overlay;
use crate::detect::{to_gray8, DetectOptions, Detection, Detector};
use crate::error::{Error, Result};
use crate::geometry::{level, Camera, Distortion, Reading};
use crate::image::{read_image, write_image, Image};
use crate::io;
use crate::solve::SolverOptions;
use crate::warp::{WarpMap, Warper};

/// Settings of the practical experiments.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PracticalOptions {
    /// Detection settings (calibration images, held-out frames before and after levelling).
    pub detect: DetectOptions,
}

/// Pixels either side of a line probed for the levelled frame's empty fill.
const FILL_PROBE_PX: f64 = 4.0;
/// Points along a line probed for empty fill.
const FILL_PROBE_POINTS: usize = 7;

/// The angle of a line with the x axis as the paper's tables give it: degrees in (-90, 90], y up, so
/// a vertical line is 90.
pub fn angle_with_x_deg(l: &[f64; 4]) -> f64 {
    let a = (-(l[3] - l[1])).atan2(l[2] - l[0]).to_degrees();
    if a > 90.0 {
        a - 180.0
    } else if a <= -90.0 {
        a + 180.0
    } else {
        a
    }
}

/// Fewest images the practical experiment takes: 2/3 of 4 (rounded up) is the
/// [`crate::solve::MIN_VIEWS_TILTED`] views a calibration needs, and one is held out.
pub const MIN_PRACTICAL_IMAGES: usize = 4;

/// Indices of the calibration and the held-out images among `n` (every third held out).
pub fn split(n: usize) -> Result<(Vec<usize>, Vec<usize>)> {
    let held: Vec<usize> = (0..n).filter(|i| i % 3 == 2).collect();
    let calib: Vec<usize> = (0..n).filter(|i| i % 3 != 2).collect();
    if held.is_empty() || calib.len() < crate::solve::MIN_VIEWS_TILTED {
        return Err(Error::Degenerate(format!(
            "the practical experiment needs at least {MIN_PRACTICAL_IMAGES} images, got {n}: it \
             calibrates on 2/3 of them ({} here; a calibration needs {} views tilted about both \
             axes) and levels the other 1/3 ({} here)",
            calib.len(),
            crate::solve::MIN_VIEWS_TILTED,
            held.len()
        )));
    }
    Ok((calib, held))
}

/// The plumb lines of a levelled frame, without those that run along its empty fill (the warped
/// frame's border).
pub fn lines_after(
    detector: &mut Detector,
    levelled: &Image,
) -> Result<(Detection, Vec<[f64; 4]>)> {
    let d = detector.detect(levelled, None)?;
    let gray = to_gray8(levelled);
    let (w, h) = (gray.width as i64, gray.height as i64);
    let empty = |x: f64, y: f64| {
        let (xi, yi) = (x.round() as i64, y.round() as i64);
        xi < 0 || yi < 0 || xi >= w || yi >= h || gray.data[(yi * w + xi) as usize] == 0
    };
    let kept = d
        .plumb_lines()
        .into_iter()
        .filter(|l| {
            (0..FILL_PROBE_POINTS).all(|k| {
                let t = k as f64 / (FILL_PROBE_POINTS - 1) as f64;
                let (x, y) = (l[0] + (l[2] - l[0]) * t, l[1] + (l[3] - l[1]) * t);
                !empty(x - FILL_PROBE_PX, y) && !empty(x + FILL_PROBE_PX, y)
            })
        })
        .collect();
    Ok((d, kept))
}

/// Mean |x_start - x_end| of lines (eq. 30 for one frame's share), and the count.
fn x_spread(lines: &[[f64; 4]]) -> (f64, usize) {
    (lines.iter().map(|l| (l[0] - l[2]).abs()).sum(), lines.len())
}

/// One line of Tables 4 and 6.
#[derive(Debug, Clone, PartialEq)]
pub struct LineRow {
    /// Raw endpoints in the held-out frame.
    pub before: [f64; 4],
    /// Its angle with the x axis, degrees.
    pub angle_before: f64,
    /// The same line in the levelled frame (undistorted, then through `H`).
    pub after: [f64; 4],
    /// Its angle, degrees.
    pub angle_after: f64,
}

/// One held-out frame's results.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldOut {
    /// File name.
    pub name: String,
    /// Its reading.
    pub reading: Reading,
    /// Tables 4 / 6.
    pub lines: Vec<LineRow>,
    /// Lines detected afresh in the levelled frame.
    pub detected_after: Vec<[f64; 4]>,
}

/// `evaluate`'s results.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The calibration from the calibration images.
    pub calibration: ImageCalibration,
    /// Calibration image names.
    pub calibration_images: Vec<String>,
    /// Per held-out frame.
    pub held_out: Vec<HeldOut>,
    /// Correction error E of eq. (30), pixels.
    pub correction_error_px: f64,
    /// Seconds calibrating (detection in both rounds included).
    pub calibrate_s: f64,
    /// Seconds levelling.
    pub correct_s: f64,
}

/// The folder's images and their readings, split.
struct Inputs {
    files: Vec<PathBuf>,
    readings: Vec<Reading>,
    calib: Vec<usize>,
    held: Vec<usize>,
}

fn inputs(images: &Path, csv: &Path) -> Result<Inputs> {
    let files = image_files(images)?;
    let rows = io::read_readings(csv, &io::ReadingsOptions::default())?;
    let readings = readings_for(&files, &rows, csv)?;
    let (calib, held) = split(files.len())?;
    Ok(Inputs {
        files,
        readings,
        calib,
        held,
    })
}

fn undistorted_to_output(camera: &Camera, h: &Matrix3<f64>, l: &[f64; 4]) -> [f64; 4] {
    let map = |x: f64, y: f64| {
        let u = camera.undistort_pixel(&Vector2::new(x, y));
        let q = h * Vector3::new(u.x, u.y, 1.0);
        (q.x / q.z, q.y / q.z)
    };
    let (a, b) = (map(l[0], l[1]), map(l[2], l[3]));
    [a.0, a.1, b.0, b.1]
}

/// The camera of a levelled frame: the same `K`, no distortion left.
pub fn levelled_camera(camera: &Camera) -> Camera {
    Camera {
        distortion: Distortion::None,
        ..*camera
    }
}

/// Calibrates from the calibration images; returns the result and the seconds it took.
fn calibrate_part(inp: &Inputs, detector: &mut Detector) -> Result<(ImageCalibration, f64)> {
    let t = Instant::now();
    let files: Vec<PathBuf> = inp.calib.iter().map(|&i| inp.files[i].clone()).collect();
    let readings: Vec<Reading> = inp.calib.iter().map(|&i| inp.readings[i]).collect();
    let cal = calibrate_from_images(
        detector,
        &files,
        &readings,
        &SolverOptions::default(),
        |_, _, _| {},
    )?;
    Ok((cal, t.elapsed().as_secs_f64()))
}

/// A held-out frame: its name, pixels, reading and levelling `H_12`.
type HeldOutFrame = (String, Image, Reading, Matrix3<f64>);

/// The held-out frames, read and checked before anything is written: each of the camera's size
/// (named), and each levelled by its reading through `r_ic` onto a canvas that holds some of it (a
/// frame levelled off the canvas would be written black and drop out of E unseen, as `correct`
/// refuses it). Returns `(name, frame, reading, H_12)`.
fn held_out_frames(
    camera: &Camera,
    inp: &Inputs,
    r_ic: &Matrix3<f64>,
) -> Result<Vec<HeldOutFrame>> {
    inp.held
        .iter()
        .map(|&i| {
            let path = &inp.files[i];
            let name = io::file_name_of(path);
            let frame = read_image(path)?;
            camera.check_size(path.display().to_string(), frame.width, frame.height)?;
            let reading = inp.readings[i];
            let h = level(camera, r_ic, &reading, None, None)?.h12;
            let map = WarpMap::correction(camera, &h, (camera.width, camera.height))?;
            if crate::pipeline::valid_fraction(&map) == 0.0 {
                return Err(Error::invalid(
                    format!("held-out frame {name}"),
                    format!(
                        "levelled with its reading ({}, {}) through the calibration, it would hold \
                         no pixel of the input: the reading or the calibration is off",
                        reading.theta_deg, reading.phi_deg
                    ),
                ));
            }
            Ok((name, frame, reading, h))
        })
        .collect()
}

/// E of eq. (30) from the summed spreads, or an error naming the held-out frames where no plumb
/// line was found after levelling (E is undefined).
fn correction_error(sum: f64, count: usize, names: &[String]) -> Result<f64> {
    if count == 0 {
        return Err(Error::Degenerate(format!(
            "no plumb line was found in any levelled held-out frame ({}): the correction error E \
             is undefined",
            names.join(", ")
        )));
    }
    Ok(sum / count as f64)
}

/// Runs `evaluate` on a folder of images and its readings, writing the report into `out`.
pub fn evaluate(
    camera: &Camera,
    images: &Path,
    csv: &Path,
    out: &Path,
    o: &PracticalOptions,
    backend: &Backend,
) -> Result<Evaluation> {
    let mut dir = ReportDir::open(out, "evaluate")?;
    let inp = inputs(images, csv)?;
    check_stems_distinct(&inp)?;
    let mut detector = Detector::on(*camera, o.detect.clone(), backend)?;
    let (cal, calibrate_s) = calibrate_part(&inp, &mut detector)?;
    let r_ic = cal.calibration.r_ic;
    let frames = held_out_frames(camera, &inp, &r_ic)?;
    let mut after_detector = Detector::on(levelled_camera(camera), o.detect.clone(), backend)?;
    let mut warper = Warper::on(backend)?;
    // The report folder only once the readings, images and calibration are known good: a run
    // refused for them leaves nothing behind, and one that fails later takes back what it wrote.
    let written = (|| {
        dir.create("overlays")?;
        let ev = evaluate_frames(
            camera,
            &inp,
            cal,
            calibrate_s,
            frames,
            (&mut detector, &mut after_detector, &mut warper),
            &mut dir,
        )?;
        write_evaluation_report(&mut dir, camera, &ev)?;
        Ok(ev)
    })();
    match written {
        Ok(ev) => {
            dir.sweep()?;
            Ok(ev)
        }
        Err(e) => {
            dir.abandon();
            Err(e)
        }
    }
}

/// Refuses held-out frames of one stem (`a.pgm`, `a.tif`): their levelled frames and overlays
/// (`<stem>_levelled.png`, ...) would overwrite each other.
fn check_stems_distinct(inp: &Inputs) -> Result<()> {
    let mut seen = std::collections::HashMap::new();
    for &i in &inp.held {
        let path = &inp.files[i];
        if let Some(other) = seen.insert(io::file_stem_of(path), io::file_name_of(path)) {
            return Err(Error::invalid(
                format!("held-out frames {other} and {}", io::file_name_of(path)),
                "share a stem, so their levelled frames and overlays would overwrite each other: \
                 rename one",
            ));
        }
    }
    Ok(())
}

/// Levels, detects and records each held-out frame of `evaluate` into `dir` (see [`evaluate`]).
fn evaluate_frames(
    camera: &Camera,
    inp: &Inputs,
    cal: ImageCalibration,
    calibrate_s: f64,
    frames: Vec<HeldOutFrame>,
    (detector, after_detector, warper): (&mut Detector, &mut Detector, &mut Warper),
    dir: &mut ReportDir,
) -> Result<Evaluation> {
    let mut held_out = Vec::new();
    let mut correct_s = 0.0;
    let (mut sum, mut count) = (0.0, 0);
    let r_ic = cal.calibration.r_ic;
    let names: Vec<String> = frames.iter().map(|f| f.0.clone()).collect();
    for (name, frame, reading, h) in frames {
        let stem = io::file_stem_of(Path::new(&name));
        let t = Instant::now();
        let levelled = warper.warp(
            &WarpMap::correction(camera, &h, (camera.width, camera.height))?,
            &frame,
        )?;
        correct_s += t.elapsed().as_secs_f64();
        write_image(&levelled, &dir.file(format!("{stem}_levelled.png"))?)?;
        // The plumb lines are found about the vertical vanishing point the calibration predicts
        // for this reading, as the calibration's own second round finds them: the search about the
        // image vertical found a rolled camera's chair edges and, at 90° of roll, the scene's
        // horizontals, which Table 6 listed as plumb lines levelled to 40-81° or to horizontal.
        let vp = crate::detect::predicted_vanishing_point(camera, &r_ic, &reading)?;
        let before = detector.detect(&frame, Some(vp))?;
        write_image(
            &draw_overlay(&frame, camera, &before),
            &dir.file(format!("overlays/{stem}_before.png"))?,
        )?;
        let (after, kept) = lines_after(after_detector, &levelled)?;
        write_image(
            &draw_overlay(&levelled, &levelled_camera(camera), &after),
            &dir.file(format!("overlays/{stem}_after.png"))?,
        )?;
        let (s, c) = x_spread(&kept);
        sum += s;
        count += c;
        let lines = before
            .plumb_lines()
            .iter()
            .map(|l| {
                let a = undistorted_to_output(camera, &h, l);
                LineRow {
                    before: *l,
                    angle_before: angle_with_x_deg(l),
                    after: a,
                    angle_after: angle_with_x_deg(&a),
                }
            })
            .collect();
        held_out.push(HeldOut {
            name,
            reading,
            lines,
            detected_after: kept,
        });
    }
    let e = correction_error(sum, count, &names)?;
    Ok(Evaluation {
        calibration_images: inp
            .calib
            .iter()
            .map(|&i| io::file_name_of(&inp.files[i]))
            .collect(),
        calibration: cal,
        held_out,
        correction_error_px: e,
        calibrate_s,
        correct_s,
    })
}

fn fmt_point(x: f64, y: f64) -> String {
    format!("({x:.1}, {y:.1})")
}

fn write_evaluation_report(dir: &mut ReportDir, camera: &Camera, ev: &Evaluation) -> Result<()> {
    let cal = &ev.calibration.calibration;
    let fig = dir.file("line_angles.png")?;
    let mut before_pts = Vec::new();
    let mut after_pts = Vec::new();
    let mut k = 0.0;
    for h in &ev.held_out {
        for l in &h.lines {
            k += 1.0;
            before_pts.push((k, l.angle_before.abs()));
            after_pts.push((k, l.angle_after.abs()));
        }
    }
    plot::panels(
        &fig,
        "line (held-out frames in order)",
        &[
            (
                "|angle with x| before levelling".into(),
                "degrees".into(),
                vec![("before".into(), before_pts)],
            ),
            (
                "|angle with x| after levelling (90 = vertical)".into(),
                "degrees".into(),
                vec![("after".into(), after_pts)],
            ),
        ],
    )?;
    let mut t = String::new();
    let _ = writeln!(t, "# Practical experiment (Algorithm 3)\n");
    let _ = writeln!(
        t,
        "Camera {}x{}, fx {:.2}, fy {:.2}, cx {:.2}, cy {:.2}, distortion lambda {} (Tables 1 and 2). {} images: \
         {} calibrate ({}), {} held out.\n",
        camera.width,
        camera.height,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        camera.distortion.lambda(),
        ev.calibration_images.len() + ev.held_out.len(),
        ev.calibration_images.len(),
        ev.calibration_images.join(", "),
        ev.held_out.len()
    );
    let _ = writeln!(t, "## Calibration (eq. 18)\n");
    let _ = writeln!(
        t,
        "```\n{}{}\n```\n",
        crate::geometry::rotation::format_matrix(&cal.r_ic, ""),
        cal.euler_summary()
    );
    let _ = writeln!(
        t,
        "Lines used {}/{}, residual RMS {:.3} px; {:.2} s (detection in both rounds included).\n",
        cal.lines_used, cal.lines_total, cal.residual_rms_px, ev.calibrate_s
    );
    let _ = writeln!(t, "## Readings of the held-out frames (Table 3)\n\n| image | theta (°) | phi (°) |\n|---|---|---|");
    for h in &ev.held_out {
        let _ = writeln!(
            t,
            "| {} | {:.4} | {:.4} |",
            h.name, h.reading.theta_deg, h.reading.phi_deg
        );
    }
    let _ = writeln!(
        t,
        "\n## Correction error (eq. 30)\n\nE = **{:.3} px** over {} lines detected in the {} levelled frames \
         (levelling took {:.3} s in all).\n",
        ev.correction_error_px,
        ev.held_out.iter().map(|h| h.detected_after.len()).sum::<usize>(),
        ev.held_out.len(),
        ev.correct_s
    );
    for (n, h) in ev.held_out.iter().enumerate() {
        let stem = io::file_stem_of(Path::new(&h.name));
        let _ = writeln!(
            t,
            "## Table 6 ({}) {}: plumb lines before and after levelling\n",
            (b'a' + (n % 26) as u8) as char,
            h.name
        );
        let _ = writeln!(t, "| Line No. | Starting point | End point | Angle (°) | Starting point after | End point after | Angle after (°) |");
        let _ = writeln!(t, "|---|---|---|---|---|---|---|");
        for (i, l) in h.lines.iter().enumerate() {
            let _ = writeln!(
                t,
                "| {} | {} | {} | {:.2} | {} | {} | {:.2} |",
                i + 1,
                fmt_point(l.before[0], l.before[1]),
                fmt_point(l.before[2], l.before[3]),
                l.angle_before,
                fmt_point(l.after[0], l.after[1]),
                fmt_point(l.after[2], l.after[3]),
                l.angle_after
            );
        }
        let _ = writeln!(
            t,
            "\nFigure 12, {}: before ![before](overlays/{stem}_before.png) after ![after](overlays/{stem}_after.png)\n",
            h.name
        );
    }
    let _ = writeln!(
        t,
        "## Line angles before and after\n\n![angles](line_angles.png)"
    );
    io::write_atomic(&dir.file("report.md")?, t.as_bytes())?;
    let js = json!({
        "experiment": "evaluate",
        "files": dir.listing(),
        "calibration_images": ev.calibration_images,
        "R_ic": (0..3).map(|i| (0..3).map(|j| cal.r_ic[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "euler_deg": cal.euler.as_vector().map(f64::to_degrees).as_slice(),
        "correction_error_px": ev.correction_error_px,
        "calibrate_s": ev.calibrate_s,
        "correct_s": ev.correct_s,
        "held_out": ev.held_out.iter().map(|h| json!({
            "name": h.name,
            "theta_deg": h.reading.theta_deg,
            "phi_deg": h.reading.phi_deg,
            "lines": h.lines.iter().map(|l| json!({
                "before": l.before, "angle_before_deg": l.angle_before,
                "after": l.after, "angle_after_deg": l.angle_after,
            })).collect::<Vec<_>>(),
            "detected_after": h.detected_after,
        })).collect::<Vec<_>>(),
    });
    io::write_atomic(&dir.file(REPORT_JSON)?, &io::json_text(&js))
}

/// One method's row of Table 7.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodResult {
    /// "proposed", "pca", "hough" or "radon".
    pub name: String,
    /// Seconds for the method's whole job on the data.
    pub time_s: f64,
    /// Correction error E of eq. (30), pixels.
    pub correction_error_px: f64,
    /// Lines E was measured on.
    pub lines: usize,
}

/// Runs `compare` on a folder of images and its readings, writing the report into `out`.
pub fn compare(
    camera: &Camera,
    images: &Path,
    csv: &Path,
    out: &Path,
    o: &PracticalOptions,
    backend: &Backend,
) -> Result<Vec<MethodResult>> {
    let mut report = ReportDir::open(out, "compare")?;
    let inp = inputs(images, csv)?;
    check_stems_distinct(&inp)?;
    let mut detector = Detector::on(*camera, o.detect.clone(), backend)?;
    let after_detector = Detector::on(levelled_camera(camera), o.detect.clone(), backend)?;
    let warper = Warper::on(backend)?;
    // The proposed method's calibration first (its time counted in its row): a run refused for
    // its readings or views leaves no report folder behind.
    let started = Instant::now();
    let proposed_r_ic = calibrate_part(&inp, &mut detector)?.0.calibration.r_ic;
    let calibrate_time = started.elapsed();
    let frames: Vec<(String, Image, Reading)> = held_out_frames(camera, &inp, &proposed_r_ic)?
        .into_iter()
        .map(|(name, frame, reading, _)| (name, frame, reading))
        .collect();
    let run = (|| {
        let proposed = (proposed_r_ic, calibrate_time);
        let results = compare_methods(
            camera,
            &frames,
            proposed,
            after_detector,
            warper,
            &mut report,
        )?;
        write_compare_report(
            &mut report,
            &frames.iter().map(|f| f.0.clone()).collect::<Vec<_>>(),
            &results,
        )?;
        Ok(results)
    })();
    match run {
        Ok(results) => {
            report.sweep()?;
            Ok(results)
        }
        Err(e) => {
            report.abandon();
            Err(e)
        }
    }
}

/// Levels `frames` by each method of Table 7 into `report` and measures E for each (see
/// [`compare`]); `proposed` is the calibration and the time it took.
fn compare_methods(
    camera: &Camera,
    frames: &[(String, Image, Reading)],
    (proposed_r_ic, calibrate_time): (Matrix3<f64>, std::time::Duration),
    mut after_detector: Detector,
    mut warper: Warper,
    report: &mut ReportDir,
) -> Result<Vec<MethodResult>> {
    report.create("overlays")?;
    let principal = Vector2::new(camera.cx, camera.cy);
    let mut results = Vec::new();
    for method in ["proposed", "pca", "hough", "radon"] {
        report.create(method)?;
        let t = Instant::now();
        let (r_ic, earlier) = if method == "proposed" {
            (Some(proposed_r_ic), calibrate_time)
        } else {
            (None, std::time::Duration::ZERO)
        };
        let mut levelled_frames = Vec::new();
        for (_, frame, reading) in frames {
            let h = match r_ic {
                Some(r) => level(camera, &r, reading, None, None)?.h12,
                None => {
                    let baseline = Baseline::ALL
                        .into_iter()
                        .find(|b| b.name() == method)
                        .ok_or_else(|| Error::invalid("method", method))?;
                    // The baselines see the undistorted frame, as the proposed method's detector does.
                    let und = WarpMap::correction(
                        camera,
                        &Matrix3::identity(),
                        (camera.width, camera.height),
                    )?;
                    let gray = warper.warp(&und, &to_gray8(frame))?;
                    let roll = estimate_roll(
                        baseline,
                        &gray.data,
                        gray.width as usize,
                        gray.height as usize,
                    );
                    roll_homography(roll, principal)
                }
            };
            let map = WarpMap::correction(camera, &h, (camera.width, camera.height))?;
            levelled_frames.push(warper.warp(&map, frame)?);
        }
        let time_s = (t.elapsed() + earlier).as_secs_f64();
        let (mut sum, mut count) = (0.0, 0);
        for ((name, _, _), levelled) in frames.iter().zip(&levelled_frames) {
            write_image(levelled, &report.file(Path::new(method).join(name))?)?;
            let (after, kept) = lines_after(&mut after_detector, levelled)?;
            let stem = io::file_stem_of(Path::new(name));
            write_image(
                &draw_overlay(levelled, &levelled_camera(camera), &after),
                &report.file(format!("overlays/{method}_{stem}.png"))?,
            )?;
            let (s, c) = x_spread(&kept);
            sum += s;
            count += c;
        }
        let names: Vec<String> = frames.iter().map(|f| f.0.clone()).collect();
        results.push(MethodResult {
            name: method.into(),
            time_s,
            // The proposed method's E must exist (Table 7 ranks by it); a baseline's frames may
            // keep no line (its column then reads NaN).
            correction_error_px: match method {
                "proposed" => correction_error(sum, count, &names)?,
                _ if count > 0 => sum / count as f64,
                _ => f64::NAN,
            },
            lines: count,
        });
    }
    Ok(results)
}

/// The paper's Table 7: (method, seconds, correction error px).
pub const PAPER_TABLE7: [(&str, f64, f64); 4] = [
    ("proposed", 7.6137, 0.50),
    ("pca", 35.3295, 3.00),
    ("hough", 561.3933, 0.77),
    ("radon", 9.3188, 0.91),
];

fn write_compare_report(
    report: &mut ReportDir,
    frames: &[String],
    results: &[MethodResult],
) -> Result<()> {
    let fig = report.file("table7_comparison.png")?;
    plot::bars(
        &fig,
        &[
            (
                "Correction error E (eq. 30)".into(),
                "pixels".into(),
                results
                    .iter()
                    .map(|r| (r.name.clone(), r.correction_error_px))
                    .collect(),
            ),
            (
                "Computation time".into(),
                "seconds".into(),
                results.iter().map(|r| (r.name.clone(), r.time_s)).collect(),
            ),
        ],
    )?;
    let best_e = results
        .iter()
        .map(|r| r.correction_error_px)
        .fold(f64::INFINITY, f64::min);
    let best_t = results
        .iter()
        .map(|r| r.time_s)
        .fold(f64::INFINITY, f64::min);
    let bold = |v: f64, best: f64, s: String| if v == best { format!("**{s}**") } else { s };
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Comparison with image-only tilt correction (Table 7)\n"
    );
    let _ = writeln!(
        t,
        "Held-out frames: {}. Corrected frames are in `<method>/`.\n",
        frames.join(", ")
    );
    let _ = writeln!(
        t,
        "## Table 7: comparison of the four methods (best in bold)\n"
    );
    let _ = writeln!(
        t,
        "| Method | {} |\n|---|{}",
        results
            .iter()
            .map(|r| r.name.as_str())
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(results.len())
    );
    let _ = writeln!(
        t,
        "| Computation time (s) | {} |",
        results
            .iter()
            .map(|r| bold(r.time_s, best_t, format!("{:.4}", r.time_s)))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(
        t,
        "| Correction error (pixel) | {} |",
        results
            .iter()
            .map(|r| bold(
                r.correction_error_px,
                best_e,
                format!("{:.3}", r.correction_error_px)
            ))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(
        t,
        "| Lines measured | {} |",
        results
            .iter()
            .map(|r| r.lines.to_string())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(
        t,
        "\nThe paper's Table 7 (System 1, its own images and machine):\n"
    );
    let _ = writeln!(
        t,
        "| Method | proposed | PCA | Hough | Radon |\n|---|---|---|---|---|"
    );
    let _ = writeln!(
        t,
        "| Computation time (s) | {} |\n| Correction error (pixel) | {} |\n",
        PAPER_TABLE7
            .iter()
            .map(|p| format!("{:.4}", p.1))
            .collect::<Vec<_>>()
            .join(" | "),
        PAPER_TABLE7
            .iter()
            .map(|p| format!("{:.2}", p.2))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(
        t,
        "Time is each method's whole job on these frames (for the proposed method: detecting the plumb lines of \
         the calibration images, calibrating, and levelling; for a baseline: estimating each frame's tilt and \
         levelling). E is measured on the plumb lines detected afresh in each method's levelled frames.\n"
    );
    let _ = writeln!(t, "![Table 7](table7_comparison.png)\n\n## Figure 13: levelled frames with the lines detected in them\n");
    for f in frames {
        let stem = io::file_stem_of(Path::new(f));
        for r in results {
            let _ = writeln!(
                t,
                "{} ({}): ![{}](overlays/{}_{stem}.png)\n",
                r.name, f, r.name, r.name
            );
        }
    }
    io::write_atomic(&report.file("report.md")?, t.as_bytes())?;
    let js = json!({
        "experiment": "compare",
        "files": report.listing(),
        "methods": results.iter().map(|r| json!({
            "name": r.name,
            "time_s": r.time_s,
            "correction_error_px": r.correction_error_px,
            "lines": r.lines,
        })).collect::<Vec<_>>(),
        "held_out": frames,
        "paper_table7": PAPER_TABLE7.iter().map(|p| json!({"name": p.0, "time_s": p.1, "correction_error_px": p.2})).collect::<Vec<_>>(),
    });
    io::write_atomic(&report.file(REPORT_JSON)?, &io::json_text(&js))
}
