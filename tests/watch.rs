//! The mount-drift watch and image-only levelling (`plumbline::watch`) on rendered street views with
//! known truth (division distortion, blur, noise, leaning poles as near-vertical clutter).
//!
//! * Drift: frames rendered at the true reading are levelled with it, or with a reading off by
//!   `OFFSET_DEG` about one inclinometer axis (the truth renders, the off reading levels). Exactly the
//!   off frames exceed `FLAG_DEG`, and their `drift_deg` is within `MAX_DRIFT_ERROR_DEG` of the true
//!   angle between the levelled frame's real vertical and the predicted one (measured through the
//!   truth: the true up direction mapped through the `R_12` used).
//! * Image-only levelling: a raw frame levelled from its own vertical vanishing point has its true
//!   vertical within `MAX_VP_LEVEL_ERROR_DEG` of the levelled camera's vertical, or is refused by the
//!   line-count rule (at most `MAX_VP_REFUSED` of the frames); the corrector fed the equivalent
//!   reading (`reading_from_up`) plans the same homography.
//! * A frame with too few lines is refused by name and count, and the watch gives it no figure.

use nalgebra::{Matrix3, Vector3};
use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::detect::{DetectOptions, Detector};
use plumbline::geometry::levelling::reading_from_up;
use plumbline::geometry::rotation::{rot_x, rot_y, rot_z};
use plumbline::geometry::{level, Camera, Reading};
use plumbline::image::{Image, PixelFormat};
use plumbline::render::FacadeScene;
use plumbline::synth;
use plumbline::warp::canvas::Canvas;
use plumbline::watch::{level_from_frame, levelled_camera, DriftWatch, MIN_AGREEING_LINES};
use plumbline::{Backend, BackendChoice};

/// The reading error of the drifted frames, degrees.
const OFFSET_DEG: f64 = 2.0;
/// The drift threshold that flags a frame, degrees (the issue's `--check-drift 0.5`).
const FLAG_DEG: f64 = 0.5;
/// Largest error of a flagged frame's `drift_deg` against the true angle, degrees.
const MAX_DRIFT_ERROR_DEG: f64 = 0.2;
/// Largest angle between the true vertical and the levelled camera's after image-only levelling.
const MAX_VP_LEVEL_ERROR_DEG: f64 = 0.3;
/// Largest disagreement between the corrector's homography from the equivalent reading and the
/// image-only levelling's, relative to the homography's norm.
const MAX_H_DIFF: f64 = 1e-9;

fn camera() -> Camera {
    synth::street_camera()
}

/// A mount a few degrees off the nominal one (as in `tests/detect.rs`).
fn mount() -> Matrix3<f64> {
    rot_z(2.0f64.to_radians())
        * rot_y((-1.5f64).to_radians())
        * rot_x(1.0f64.to_radians())
        * synth::system1_nominal_mount()
}

/// Supersamples per pixel side of the rendered frames (the scene's default is 4: 2 renders four
/// times faster and keeps the blur, the noise and the detections' quality).
const SUPERSAMPLE: u32 = 2;

fn render(seed: u64, reading: &Reading) -> Image {
    let mut scene = FacadeScene::street(seed);
    scene.supersample = SUPERSAMPLE;
    scene
        .render(&camera(), &mount(), reading, PixelFormat::Gray8, seed)
        .expect("render")
}

/// The true up direction in the camera frame.
fn true_up(reading: &Reading) -> Vector3<f64> {
    mount().transpose() * reading.up_in_inclinometer().expect("up")
}

/// The angle, degrees, between the level camera's vertical (`-e_y`) and `r12 * up` (the true vertical
/// after levelling with `r12`).
fn levelled_error_deg(r12: &Matrix3<f64>, up: &Vector3<f64>) -> f64 {
    let u = (r12 * up).normalize();
    u.cross(&-Vector3::y())
        .norm()
        .atan2(u.dot(&-Vector3::y()))
        .to_degrees()
}

/// The reading error `(theta, phi)` of drift frame `i`, degrees: every other frame is off, about
/// theta (a roll drift of this mount: lines lean in the levelled frame) or phi (a pitch drift: they
/// converge), with either sign.
fn offset(i: usize) -> (f64, f64) {
    match i % 6 {
        1 => (OFFSET_DEG, 0.0),
        3 => (0.0, -OFFSET_DEG),
        5 => (-OFFSET_DEG, 0.0),
        _ => (0.0, 0.0),
    }
}

/// Frames of the drift test, and the first seed of its scenes.
const DRIFT_FRAMES: usize = 6;
const DRIFT_SEED: u64 = 200;
/// Frames of the image-only levelling test, and the first seed of its scenes.
const VP_FRAMES: usize = 4;
const VP_SEED: u64 = 300;
/// Of those, at most this many may be refused for too few agreeing lines (frame 2, seed 302, shows
/// three plumb lines: the rest of its near-vertical edges are leaning poles).
const MAX_VP_REFUSED: usize = 1;

#[test]
fn drift_flags_exactly_the_frames_levelled_with_an_off_reading() {
    let cam = camera();
    let readings = synth::system1_readings();
    let backend = Backend::Cpu;
    let options = CorrectorOptions {
        backend: BackendChoice::Cpu,
        ..CorrectorOptions::default()
    };
    let mut corrector = Corrector::on(cam, mount(), options, &backend).expect("corrector");
    let mut watch: Option<DriftWatch> = None;
    let mut out = Image::new(0, 0, PixelFormat::Gray8);
    for i in 0..DRIFT_FRAMES {
        let truth = readings[i % readings.len()];
        let (dt, dp) = offset(i);
        let used = Reading::new(truth.theta_deg + dt, truth.phi_deg + dp).expect("reading");
        let frame = render(DRIFT_SEED + i as u64, &truth);
        let h = corrector
            .correct_into(&frame, &used, &mut out)
            .expect("level");
        let lv = level(&cam, &mount(), &used, None, None).expect("levelling");
        let (k_out, planned, _) = levelled_camera(&cam, &lv, Canvas::Same).expect("output camera");
        assert!((planned - h).norm() < 1e-9 * h.norm());
        match watch.as_mut() {
            Some(w) => w.set_output(k_out).expect("output"),
            None => {
                watch =
                    Some(DriftWatch::new(k_out, DetectOptions::default(), &backend).expect("watch"))
            }
        }
        let w = watch.as_mut().expect("watch");
        let m = w.measure_detailed(&out).expect("measure");
        let true_deg = levelled_error_deg(&lv.r12, &true_up(&truth));
        eprintln!(
            "frame {i}: offset ({dt}, {dp}) true {true_deg:.4} drift {:?} lines {}",
            m.drift_deg, m.plumb_lines
        );
        let drift = m.drift_deg.expect("enough lines");
        if (dt, dp) == (0.0, 0.0) {
            assert!(drift < FLAG_DEG, "frame {i}: {drift}");
        } else {
            assert!(drift > FLAG_DEG, "frame {i}: {drift}");
            assert!(
                (drift - true_deg).abs() <= MAX_DRIFT_ERROR_DEG,
                "frame {i}: drift {drift} true {true_deg}"
            );
        }
    }
}

#[test]
fn a_frame_without_a_reading_is_levelled_from_its_own_vertical() {
    let cam = camera();
    let backend = Backend::Cpu;
    let mut det = Detector::on(cam, DetectOptions::default(), &backend).expect("detector");
    let options = CorrectorOptions {
        backend: BackendChoice::Cpu,
        ..CorrectorOptions::default()
    };
    let corrector = Corrector::on(cam, mount(), options, &backend).expect("corrector");
    let readings = synth::system1_readings();
    let mut refused = 0;
    for i in 0..VP_FRAMES {
        let truth = readings[(3 * i + 1) % readings.len()];
        let frame = render(VP_SEED + i as u64, &truth);
        let fl = match level_from_frame(&mut det, &frame, None, None) {
            Ok(fl) => fl,
            Err(e) => {
                // A sparse frame is refused by the line-count rule, never levelled wrongly.
                let e = e.to_string();
                eprintln!("frame {i}: {e}");
                assert!(e.contains("needed to level it without a reading"), "{e}");
                refused += 1;
                continue;
            }
        };
        let err = levelled_error_deg(&fl.levelling.r12, &true_up(&truth));
        let with_reading = level(&cam, &mount(), &truth, None, None).expect("level");
        eprintln!(
            "frame {i}: {} lines, error {err:.4} deg (reading's {:.2e})",
            fl.plumb_lines,
            levelled_error_deg(&with_reading.r12, &true_up(&truth))
        );
        assert!(err <= MAX_VP_LEVEL_ERROR_DEG, "frame {i}: {err}");
        // The corrector levels with the equivalent reading exactly as the image-only levelling does.
        let equivalent = reading_from_up(&mount(), &fl.up_cam).expect("equivalent reading");
        let (h, _) = corrector.homography(&equivalent).expect("homography");
        assert!((h - fl.levelling.h12).norm() <= MAX_H_DIFF * h.norm());
    }
    assert!(
        refused <= MAX_VP_REFUSED,
        "{refused} of {VP_FRAMES} frames refused"
    );
}

#[test]
fn a_frame_with_too_few_lines_is_refused_by_count() {
    let cam = camera();
    let backend = Backend::Cpu;
    // A flat grey frame with one dark bar: at most its two edges.
    let mut frame = Image::new(cam.width, cam.height, PixelFormat::Gray8);
    frame.data.fill(140);
    for y in 0..cam.height as usize {
        for x in 500..530 {
            frame.data[y * cam.width as usize + x] = 40;
        }
    }
    let mut det = Detector::on(cam, DetectOptions::default(), &backend).expect("detector");
    let err = level_from_frame(&mut det, &frame, None, None)
        .expect_err("too few lines")
        .to_string();
    eprintln!("{err}");
    assert!(
        err.contains(&format!("fewer than the {MIN_AGREEING_LINES} needed")),
        "{err}"
    );
    assert!(err.contains("plumb line"), "{err}");
    // The same frame as a levelled one: no drift figure.
    let pinhole = Camera {
        distortion: plumbline::geometry::Distortion::None,
        ..cam
    };
    let mut watch = DriftWatch::new(pinhole, DetectOptions::default(), &backend).expect("watch");
    assert_eq!(watch.measure(&frame).expect("measure"), None);
}

#[test]
#[ignore = "the accuracy survey behind the README's figures (SEEDS=n)"]
fn survey() {
    let cam = camera();
    let backend = Backend::Cpu;
    let n: u64 = std::env::var("SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(24);
    let mut det = Detector::on(cam, DetectOptions::default(), &backend).expect("detector");
    let options = CorrectorOptions {
        backend: BackendChoice::Cpu,
        ..CorrectorOptions::default()
    };
    let mut corrector = Corrector::on(cam, mount(), options, &backend).expect("corrector");
    let pinhole = Camera {
        distortion: plumbline::geometry::Distortion::None,
        ..cam
    };
    let mut watch = DriftWatch::new(pinhole, DetectOptions::default(), &backend).expect("watch");
    let readings = synth::system1_readings();
    let mut out = Image::new(0, 0, PixelFormat::Gray8);
    for i in 0..n {
        let truth = readings[(i as usize * 5 + 1) % readings.len()];
        let frame = render(500 + i, &truth);
        let vp = match level_from_frame(&mut det, &frame, None, None) {
            Ok(fl) => format!(
                "{:.4} ({} lines)",
                levelled_error_deg(&fl.levelling.r12, &true_up(&truth)),
                fl.plumb_lines
            ),
            Err(e) => format!("refused: {e}"),
        };
        let mut drift = String::new();
        for (dt, dp) in [(0.0, 0.0), (OFFSET_DEG, 0.0), (0.0, -OFFSET_DEG)] {
            let used = Reading::new(truth.theta_deg + dt, truth.phi_deg + dp).expect("reading");
            corrector
                .correct_into(&frame, &used, &mut out)
                .expect("level");
            let lv = level(&cam, &mount(), &used, None, None).expect("levelling");
            let t = levelled_error_deg(&lv.r12, &true_up(&truth));
            let m = watch.measure_detailed(&out).expect("measure");
            drift += &format!(
                " | true {t:.3} drift {:?} sigma {:?} ({})",
                m.drift_deg.map(|d| (d * 1e4).round() / 1e4),
                m.sigma_deg.map(|d| (d * 1e4).round() / 1e4),
                m.plumb_lines
            );
        }
        eprintln!("SURVEY seed {}: vp {vp}{drift}", 500 + i);
    }
}

/// `correct --check-drift 0.5 --fallback vp --report` on a folder: the frames levelled with an off
/// reading are exactly those named, their `drift_deg` near the true offset; the frame without a
/// reading is levelled from its own vertical (`"vp"` in the report) to within the tolerance.
#[test]
fn the_batch_names_drifted_frames_and_levels_unread_ones_from_their_vertical() {
    let dir = crate::util::TempDir::new("drift-cli");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("mkdir");
    let truth: Vec<Reading> = (0..4)
        .map(|i| Reading::new(1.0 + 0.5 * i as f64, -1.5 + 0.3 * i as f64).expect("reading"))
        .collect();
    let mut csv = String::from("image,theta,phi\n");
    for (i, r) in truth.iter().enumerate() {
        let name = format!("f{i}.png");
        plumbline::image::write_image(&render(DRIFT_SEED + i as u64, r), &frames.join(&name))
            .expect("write");
        // Frame 1's reading is off by 2 degrees; frame 3 has none.
        let off = if i == 1 { OFFSET_DEG } else { 0.0 };
        if i != 3 {
            csv.push_str(&format!("{name},{},{}\n", r.theta_deg + off, r.phi_deg));
        }
    }
    let csv = dir.write("readings.csv", &csv);
    let cam = dir.join("camera.json");
    plumbline::io::write_camera(&cam, &camera()).expect("camera");
    let calib = crate::correct_cli::write_calibration(&dir, &mount());
    let o = crate::util::plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", &cam)
        .flag("--calib", &calib)
        .flag("--readings", &csv)
        .flag("--check-drift", "0.5")
        .flag("--fallback", "vp")
        .flag("--report", "r.jsonl")
        .io(&frames, "out")
        .ok();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let named: Vec<&str> = stderr.lines().filter(|l| l.starts_with("drift:")).collect();
    assert_eq!(named.len(), 1, "{stderr}");
    assert!(named[0].contains("frame f1.png"), "{stderr}");
    assert!(stdout.contains("1 over the 0.5° drift limit"), "{stdout}");
    assert!(
        stdout.contains("1 levelled from their own vertical"),
        "{stdout}"
    );
    let report: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("r.jsonl"))
        .expect("report")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(report.len(), 4);
    let k = camera().k();
    for (i, l) in report.iter().enumerate() {
        let h = Matrix3::from_fn(|r, c| l["H"][r][c].as_f64().expect("H"));
        // The levelling rotation the frame was levelled with (same-size canvas: K_out = K).
        let r12 = k.try_inverse().expect("K") * h * k;
        let r12 = r12 / r12.determinant().cbrt();
        let err = levelled_error_deg(&r12, &true_up(&truth[i]));
        eprintln!(
            "frame {i}: source {} drift {} true error {err:.3}°",
            l["source"], l["drift_deg"]
        );
        match i {
            1 => {
                let d = l["drift_deg"].as_f64().expect("drift measured");
                assert!(
                    (d - err).abs() <= MAX_DRIFT_ERROR_DEG,
                    "drift {d} vs true {err}"
                );
                // Named because it is over the limit by more than two standard deviations.
                let sigma = l["drift_sigma_deg"].as_f64().expect("sigma");
                assert!(d - 2.0 * sigma > 0.5, "drift {d} sigma {sigma}");
                let lines = l["drift_lines"].as_u64().expect("lines");
                assert!(lines >= MIN_AGREEING_LINES as u64, "{lines} lines");
            }
            3 => {
                assert_eq!(l["source"], "vp");
                assert!(
                    l["theta_deg"].is_number(),
                    "the reading the vertical implies"
                );
                assert!(err <= MAX_VP_LEVEL_ERROR_DEG, "vp levelling {err}°");
            }
            _ => {
                assert_eq!(l["source"], "reading");
                assert!(l["drift_deg"].as_f64().expect("drift") < FLAG_DEG);
            }
        }
    }
}

/// The empty canvas about a levelled frame: its border leans with the levelling and is a long
/// straight edge. In `tests/data/watch/` two demo views (`assets/scene/view09.jpg`, `view12.jpg`)
/// are masked to a feathered disc, so that they keep few plumb lines of their own; levelled with
/// their true readings on the same-size canvas, the watch measured the border (9.36° and 6.50° of
/// drift). With the empty canvas filled from each row's nearest pixel with a source
/// (`DriftWatch::measure_levelled`), neither is flagged at `FLAG_DEG`.
#[test]
fn the_empty_canvas_border_is_no_plumb_line() {
    let dir = crate::util::TempDir::new("drift-border");
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/watch");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("frames");
    for name in ["view09_c700_r180.jpg", "view12_c700_r130.jpg"] {
        std::fs::copy(data.join(name), frames.join(name)).expect("copy");
    }
    let o = crate::util::plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", scene.join("camera.json"))
        .flag("--calib", scene.join("truth.json"))
        .flag("--readings", data.join("readings.csv"))
        .flag("--check-drift", FLAG_DEG.to_string())
        .flag("--report", "r.jsonl")
        .io(&frames, "out")
        .ok();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("drift:"), "{stderr}");
    let report = std::fs::read_to_string(dir.join("r.jsonl")).expect("report");
    for line in report.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("json");
        eprintln!(
            "{}: drift {} sigma {} lines {}",
            v["frame"], v["drift_deg"], v["drift_sigma_deg"], v["drift_lines"]
        );
        let d = v["drift_deg"].as_f64().expect("measured");
        assert!(d < FLAG_DEG, "{}: drift {d}°", v["frame"]);
    }
    assert_eq!(report.lines().count(), 2);
}

/// Pieces of one edge lie on one image line and meet anywhere along it: no vertical, however many.
#[test]
fn pieces_of_one_edge_give_no_vertical() {
    let cam = camera();
    let backend = Backend::Cpu;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut frame = Image::new(cam.width, cam.height, PixelFormat::Gray8);
    for y in 0..h {
        // Six pieces of one dark-to-light step, 80 rows each with 40-row gaps.
        let on = (y % 120) < 80 && (40..760).contains(&y);
        for x in 0..w {
            frame.data[y * w + x] = if on && x < 512 { 60 } else { 170 };
        }
    }
    let mut det = Detector::on(cam, DetectOptions::default(), &backend).expect("detector");
    let found = det.detect(&frame, None).expect("detect");
    let plumb = found.lines.iter().filter(|l| l.plumb).count();
    eprintln!("{plumb} plumb pieces");
    assert!(
        plumb >= MIN_AGREEING_LINES,
        "the pieces were not found: {plumb}"
    );
    let err = level_from_frame(&mut det, &frame, None, None)
        .expect_err("one line")
        .to_string();
    eprintln!("{err}");
    assert!(err.contains("1 distinct image line"), "{err}");
}
