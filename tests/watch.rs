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
                " | true {t:.3} drift {:?} ({})",
                m.drift_deg.map(|d| (d * 1e4).round() / 1e4),
                m.plumb_lines
            );
        }
        eprintln!("SURVEY seed {}: vp {vp}{drift}", 500 + i);
    }
}
