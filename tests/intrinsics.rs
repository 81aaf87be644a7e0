//! `plumbline calibrate-camera` and `import-camera` on real files: OpenCV's sample chessboard views
//! (`assets/chessboard/`, 13 left and 13 right views, 9 x 6 inner corners, 25 mm) against OpenCV's own
//! `calibrateCamera` on the same images, synthetic boards with known intrinsics and distortion, and
//! OpenCV calibration files.
//!
//! Tolerances: every board found; RMS reprojection error <= `MAX_RMS_PX`; focal lengths within
//! `FOCAL_TOLERANCE` (relative) and the principal point within `PRINCIPAL_TOLERANCE_PX` of OpenCV's;
//! synthetic boards recover fx, fy within `SYNTH_FOCAL_TOLERANCE`, cx, cy within
//! `SYNTH_PRINCIPAL_PX` and lambda within `SYNTH_LAMBDA`.

use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};
use plumbline::geometry::rotation::{rot_x, rot_y, rot_z};
use plumbline::geometry::{Camera, Distortion};
use plumbline::image::{write_image, Image, PixelFormat};
use plumbline::intrinsics::{calibrate_from_boards, LensModel};
use plumbline::io;

use crate::util::{Cmd, TempDir};

const MAX_RMS_PX: f64 = 0.5;
const FOCAL_TOLERANCE: f64 = 0.01;
const PRINCIPAL_TOLERANCE_PX: f64 = 3.0;
const SYNTH_FOCAL_TOLERANCE: f64 = 0.005;
const SYNTH_PRINCIPAL_PX: f64 = 1.5;
const SYNTH_LAMBDA: f64 = 0.01;

/// OpenCV 5.1 `calibrateCamera` on the same views (assets/opencv/README.md): fx, fy, cx, cy.
const OPENCV_LEFT: [f64; 4] = [536.0734, 536.0163, 342.3705, 235.5369];
const OPENCV_RIGHT: [f64; 4] = [542.3549, 541.6151, 328.3242, 246.9474];

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

fn views(side: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(assets().join("chessboard"))
        .expect("chessboard assets")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(side))
        })
        .collect();
    v.sort();
    v
}

fn check_against_opencv(side: &str, reference: [f64; 4]) {
    let dir = TempDir::new(side);
    let out = dir.join("camera.json");
    let files = views(side);
    assert_eq!(files.len(), 13);
    Cmd::calibrate_camera(dir.path(), "9x6", "0.025", &out, &files).ok();
    let cam = io::read_camera(&out).expect("a valid camera file");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("read")).expect("json");
    let rms = v["rms_reprojection_px"]
        .as_f64()
        .expect("rms_reprojection_px");
    let per_view = v["views"].as_array().expect("views");
    assert_eq!(per_view.len(), 13, "all boards found");
    assert!(v["boards_not_found"].as_array().expect("list").is_empty());
    eprintln!(
        "{side}: rms {rms:.3} fx {:.2} fy {:.2} cx {:.2} cy {:.2} lambda {:.4}",
        cam.fx,
        cam.fy,
        cam.cx,
        cam.cy,
        cam.distortion.lambda()
    );
    assert!(rms <= MAX_RMS_PX, "{side}: RMS {rms}");
    for (got, want, what) in [(cam.fx, reference[0], "fx"), (cam.fy, reference[1], "fy")] {
        assert!(
            ((got - want) / want).abs() <= FOCAL_TOLERANCE,
            "{side}: {what} {got} vs OpenCV {want}"
        );
    }
    for (got, want, what) in [(cam.cx, reference[2], "cx"), (cam.cy, reference[3], "cy")] {
        assert!(
            (got - want).abs() <= PRINCIPAL_TOLERANCE_PX,
            "{side}: {what} {got} vs OpenCV {want}"
        );
    }
    assert!(cam.distortion.lambda() < 0.0, "barrel distortion");
}

#[test]
fn left_views_match_opencv() {
    check_against_opencv("left", OPENCV_LEFT);
}

#[test]
fn right_views_match_opencv() {
    check_against_opencv("right", OPENCV_RIGHT);
}

/// The first `count` views damaged as a cut edge damages them: the first row's first four corners
/// 6 px further out.
fn cut_edges(found: &mut plumbline::intrinsics::BoardViews, count: usize) {
    for v in found.views.iter_mut().take(count) {
        let out = (v.pixels[0] - v.pixels[9]).normalize() * 6.0;
        for p in v.pixels.iter_mut().take(4) {
            *p += out;
        }
    }
}

/// Views whose corners fit badly (a board cut off at the frame's edge: its outer corners a few
/// pixels out) are left out of the fit and named; three among thirteen moved cy by 2 px, exit 0.
#[test]
fn views_whose_corners_fit_badly_are_left_out_and_named() {
    use plumbline::intrinsics::{calibrate_views, find_boards};
    let files = views("left");
    let clean = find_boards(&files, 9, 6, 0.025).expect("boards");
    let reference = calibrate_views(clean.clone(), LensModel::Division).expect("clean fit");
    assert!(reference.not_found.is_empty(), "{:?}", reference.not_found);
    let mut damaged = clean;
    cut_edges(&mut damaged, 3);
    let names: Vec<String> = damaged
        .views
        .iter()
        .take(3)
        .map(|v| v.name.clone())
        .collect();
    let fit = calibrate_views(damaged, LensModel::Division).expect("fit");
    assert_eq!(fit.result.per_view.len(), 10, "{:?}", fit.result.per_view);
    for name in &names {
        assert!(
            fit.not_found
                .iter()
                .any(|n| n.starts_with(name.as_str()) && n.contains("left out of the fit")),
            "{name}: {:?}",
            fit.not_found
        );
    }
    let (a, b) = (&fit.result.camera, &reference.result.camera);
    assert!(
        ((a.fx - b.fx) / b.fx).abs() < 0.005 && (a.cy - b.cy).abs() < 1.5,
        "fx {} cy {} against {} {}",
        a.fx,
        a.cy,
        b.fx,
        b.cy
    );
}

/// With most views bad (eight of thirteen cut off) the views that fit well still set the bar:
/// the bad ones are left out (measured against the median, a bad view's own error, none was:
/// RMS 1.37 px, fx 2% off, exit 0).
#[test]
fn most_views_fitting_badly_are_still_left_out() {
    use plumbline::intrinsics::{calibrate_views, find_boards};
    let clean = find_boards(&views("left"), 9, 6, 0.025).expect("boards");
    let reference = calibrate_views(clean.clone(), LensModel::Division).expect("clean fit");
    assert!(reference.poor_fit.is_none(), "{:?}", reference.poor_fit);
    let mut damaged = clean;
    cut_edges(&mut damaged, 8);
    let fit = calibrate_views(damaged, LensModel::Division).expect("fit");
    assert_eq!(fit.result.per_view.len(), 5, "{:?}", fit.not_found);
    let (a, b) = (&fit.result.camera, &reference.result.camera);
    assert!(
        ((a.fx - b.fx) / b.fx).abs() < 0.01 && fit.result.rms_px < 0.5,
        "fx {} against {}, rms {}",
        a.fx,
        b.fx,
        fit.result.rms_px
    );
    assert!(fit.poor_fit.is_none(), "{:?}", fit.poor_fit);
}

/// Corners blurred everywhere (every corner 2 px astray, no view worse than the rest) fit at an
/// RMS over 1 px: the camera is written, and a warning names the fit as poor and its worst views.
#[test]
fn a_poor_fit_is_reported_with_its_worst_views() {
    use plumbline::intrinsics::{calibrate_views, find_boards, POOR_FIT_RMS_PX};
    let mut found = find_boards(&views("left"), 9, 6, 0.025).expect("boards");
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for v in found.views.iter_mut() {
        for p in v.pixels.iter_mut() {
            p.x += 6.0 * uniform();
            p.y += 6.0 * uniform();
        }
    }
    let fit = calibrate_views(found, LensModel::Division).expect("fit");
    assert!(
        fit.result.rms_px > POOR_FIT_RMS_PX,
        "rms {}",
        fit.result.rms_px
    );
    let warning = fit.poor_fit.expect("a poor-fit warning");
    let worst = fit
        .result
        .per_view
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .expect("views");
    assert!(
        warning.contains("poorly") && warning.contains(worst.0.as_str()),
        "{warning}"
    );
}

/// One pose photographed again (the board moved a few pixels, not turned) does not determine the
/// camera: refused, saying so (the fit's nonsense, fx and fy 29-fold apart, was blamed on a
/// mistyped number).
#[test]
fn views_of_one_pose_are_refused_as_such() {
    let dir = TempDir::new("one_pose");
    let view = plumbline::image::read_image(&views("left")[0]).expect("view");
    let (w, h) = (view.width as usize, view.height as usize);
    let files: Vec<PathBuf> = (0..4)
        .map(|k| {
            // Shifted right and down by k pixels (the edge repeated).
            let mut data = vec![0u8; w * h];
            for y in 0..h {
                for x in 0..w {
                    data[y * w + x] = view.data[y.saturating_sub(k) * w + x.saturating_sub(k)];
                }
            }
            let img =
                Image::from_raw(view.width, view.height, PixelFormat::Gray8, data).expect("img");
            let path = dir.join(&format!("moved{k}.png"));
            write_image(&img, &path).expect("write");
            path
        })
        .collect();
    let out = dir.join("camera.json");
    Cmd::calibrate_camera(dir.path(), "9x6", "0.025", &out, &files).fails(&[
        "the board faces the camera alike in every view",
        "tilt the board differently",
    ]);
    assert!(!out.exists());
}

/// Largest distance, pixels, between a corner found in a rescaled view and the full view's corner
/// scaled with it (OpenCV's centre-of-pixel convention): the corners are refined on each view
/// alone, so they agree to a fraction of a pixel, while a corner taken from clutter is off by half
/// a cell (11-24 px at 0.9x before the grid's growth took strength into account).
const RESCALED_CORNER_PX: f64 = 0.6;

/// A sample view (gray), the 9x6 board found in it, and the view as an `image` crate buffer to
/// rescale or paste.
fn view_and_board(
    path: &Path,
) -> (
    Image,
    plumbline::intrinsics::chessboard::BoardCorners,
    image::GrayImage,
) {
    let full = plumbline::image::read_image(path).expect("view");
    let found = plumbline::intrinsics::chessboard::find_chessboard(&full, 9, 6)
        .expect("the board in the full view");
    let gray = image::GrayImage::from_raw(full.width, full.height, full.data.clone())
        .expect("a gray view");
    (full, found, gray)
}

/// Distance from `want` to the nearest of `points` (a board's corners, whatever their labelling:
/// a half turn of the board is the same board).
fn nearest(points: &[Vector2<f64>], want: Vector2<f64>) -> f64 {
    points
        .iter()
        .map(|p| (p - want).norm())
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn boards_in_rescaled_views_keep_every_corner_in_place() {
    use image::imageops::{resize, FilterType};
    use plumbline::intrinsics::chessboard::{find_chessboard, largest_bend};
    let mut worst: f64 = 0.0;
    for path in views("left").into_iter().chain(views("right")) {
        let (full, found, gray) = view_and_board(&path);
        assert!(
            largest_bend(&found.points, 9, 6) < 0.2,
            "{}",
            path.display()
        );
        // A corner half a cell astray bends its row and column sharply.
        let mut astray = found.points.clone();
        astray[22] += 0.5 * (found.points[23] - found.points[22]);
        assert!(largest_bend(&astray, 9, 6) > 0.5, "{}", path.display());
        // A board's own border (its margin against the frame it is held in) is no more board, in
        // any view at any scale; one corner short along a side, the true next row is.
        assert_eq!(found.larger, None, "{}", path.display());
        let short = find_chessboard(&full, 8, 6).expect("8x6 inside the 9x6 board");
        assert_eq!(short.larger, Some((9, 6)), "{}", path.display());
        // Down to 192 x 144 frames (squares of 8-10 px): the search scale follows the board, not
        // the frame (a 320 x 240 view had been found in 1 of 13).
        for scale in [0.3, 0.4, 0.5, 0.55, 0.6, 0.8, 0.9, 1.25] {
            let (w, h) = (
                (f64::from(full.width) * scale).round() as u32,
                (f64::from(full.height) * scale).round() as u32,
            );
            let small = resize(&gray, w, h, FilterType::Triangle);
            let img = Image::from_raw(w, h, PixelFormat::Gray8, small.into_raw()).expect("image");
            let name = format!("{} at {scale}x", path.display());
            let board = find_chessboard(&img, 9, 6).unwrap_or_else(|| panic!("{name}: no board"));
            assert_eq!(board.larger, None, "{name}");
            let (sx, sy) = (
                f64::from(w) / f64::from(full.width),
                f64::from(h) / f64::from(full.height),
            );
            // Each corner of the full view has one found at its scaled place (whatever the
            // labelling: a half turn of the board is the same board).
            for q in &found.points {
                let want = Vector2::new((q.x + 0.5) * sx - 0.5, (q.y + 0.5) * sy - 0.5);
                let d = nearest(&board.points, want);
                worst = worst.max(d);
                assert!(
                    d <= RESCALED_CORNER_PX,
                    "{name}: no corner within {RESCALED_CORNER_PX} px of ({:.1}, {:.1}): {d:.2}",
                    want.x,
                    want.y
                );
            }
        }
    }
    eprintln!("rescaled views: worst corner {worst:.3} px");
}

/// A small board in a large frame: each view at half size, pasted into a full-size frame of mid
/// gray, is found with every corner at its place, and its border is not taken for more board
/// (at the frame's scale the X-corner test's ring had reached over the board's margin: 11 of 13
/// views showed "a 9x7 grid" and calibrate-camera refused the board as larger than asked).
#[test]
fn a_small_board_in_a_large_frame_is_found_whole_and_no_larger() {
    use image::imageops::{resize, FilterType};
    use plumbline::intrinsics::chessboard::find_chessboard;
    const OFFSET: (u32, u32) = (60, 40);
    for path in views("left") {
        let (full, found, gray) = view_and_board(&path);
        let small = resize(&gray, full.width / 2, full.height / 2, FilterType::Triangle);
        let mut frame = image::GrayImage::from_pixel(full.width, full.height, image::Luma([128]));
        image::imageops::replace(&mut frame, &small, OFFSET.0.into(), OFFSET.1.into());
        let img = Image::from_raw(
            full.width,
            full.height,
            PixelFormat::Gray8,
            frame.into_raw(),
        )
        .expect("image");
        let name = path.display();
        let board = find_chessboard(&img, 9, 6).unwrap_or_else(|| panic!("{name}: no board"));
        assert_eq!(board.larger, None, "{name}");
        for q in &found.points {
            let want = (q + Vector2::repeat(0.5)) * 0.5 - Vector2::repeat(0.5)
                + Vector2::new(f64::from(OFFSET.0), f64::from(OFFSET.1));
            let d = nearest(&board.points, want);
            assert!(d <= RESCALED_CORNER_PX, "{name}: {d:.2} px from ({want})");
        }
    }
}

/// A board of low contrast (each view's levels compressed to 100 + 0.08 v: black and white about
/// 20 levels apart, as through haze or dim light) is found in every view with the corners of the
/// full-contrast view (none was found before the ring test's contrast floor came down to 8 levels).
#[test]
fn a_board_of_low_contrast_is_found() {
    use plumbline::intrinsics::chessboard::find_chessboard;
    const LOW_CONTRAST_CORNER_PX: f64 = 0.3;
    for path in views("left") {
        let (full, found, _) = view_and_board(&path);
        let dim: Vec<u8> = full
            .data
            .iter()
            .map(|&v| (100.0 + 0.08 * f64::from(v)).round() as u8)
            .collect();
        let img = Image::from_raw(full.width, full.height, PixelFormat::Gray8, dim).expect("image");
        let name = path.display();
        let board = find_chessboard(&img, 9, 6).unwrap_or_else(|| panic!("{name}: no board"));
        for q in &found.points {
            let d = nearest(&board.points, *q);
            assert!(d <= LOW_CONTRAST_CORNER_PX, "{name}: {d:.2} px from ({q})");
        }
    }
}

/// A 12 MP frame is searched at its own scale (no enlarged search caps it): the view enlarged
/// 6.25x (4000 x 3000) gives the full view's corners at their place.
#[test]
fn a_board_in_a_12_mp_frame_is_found() {
    use image::imageops::{resize, FilterType};
    use plumbline::intrinsics::chessboard::find_chessboard;
    const SCALE: f64 = 6.25;
    let path = &views("left")[0];
    let (_, found, gray) = view_and_board(path);
    let (w, h) = (4000, 3000);
    let big = resize(&gray, w, h, FilterType::Triangle);
    let img = Image::from_raw(w, h, PixelFormat::Gray8, big.into_raw()).expect("image");
    let board = find_chessboard(&img, 9, 6).expect("the board in the 12 MP frame");
    assert_eq!(board.larger, None);
    for q in &found.points {
        let want = (q + Vector2::repeat(0.5)) * SCALE - Vector2::repeat(0.5);
        let d = nearest(&board.points, want);
        assert!(d <= RESCALED_CORNER_PX * SCALE, "{d:.2} px from ({want})");
    }
}

/// Renders a `cols x rows` inner-corner board (squares `square` m, one square of white margin) seen
/// by `cam` at pose (R, t), 3x3 supersampled, with a little noise.
fn render_board(
    cam: &Camera,
    r: &nalgebra::Matrix3<f64>,
    t: &Vector3<f64>,
    cols: usize,
    rows: usize,
    square: f64,
    seed: u64,
) -> Image {
    let mut img = Image::new(cam.width, cam.height, PixelFormat::Gray8);
    let rt = r.transpose();
    let mut rng = plumbline::synth::Rng::new(seed);
    for y in 0..cam.height {
        for x in 0..cam.width {
            let mut acc = 0.0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let p = Vector2::new(
                        x as f64 - 1.0 / 3.0 + sx as f64 / 3.0,
                        y as f64 - 1.0 / 3.0 + sy as f64 / 3.0,
                    );
                    let ray = rt * cam.ray(&p);
                    let o = -(rt * t);
                    let k = -o.z / ray.z;
                    let b = o + ray * k;
                    // Board squares run from -1 to cols (x) and -1 to rows (y) in square units.
                    let (u, v) = (b.x / square + 1.0, b.y / square + 1.0);
                    let inside = k > 0.0
                        && u >= -1.0
                        && v >= -1.0
                        && u < cols as f64 + 2.0
                        && v < rows as f64 + 2.0;
                    let on_squares =
                        u >= 0.0 && v >= 0.0 && u < cols as f64 + 1.0 && v < rows as f64 + 1.0;
                    acc += if !inside {
                        0.35
                    } else if on_squares && ((u.floor() as i64 + v.floor() as i64) % 2 == 0) {
                        0.1
                    } else {
                        0.9
                    };
                }
            }
            let val = (acc / 9.0 * 255.0 + 1.5 * rng.normal())
                .round()
                .clamp(0.0, 255.0);
            img.data[(y * cam.width + x) as usize] = val as u8;
        }
    }
    img
}

/// The synthetic board: 9x6 inner corners, 30 mm squares.
const SYNTH_BOARD: (usize, usize, f64) = (9, 6, 0.03);
/// How many views of it [`write_boards`] renders.
const SYNTH_VIEWS: usize = 10;

/// [`SYNTH_BOARD`] rendered through `truth` in [`SYNTH_VIEWS`] poses and written into `dir` as
/// `board00.png`...: `pose(k, centre)` gives view k's rotation and translation, `centre` being
/// the board's centre in its own frame.
fn write_boards(
    dir: &TempDir,
    truth: &Camera,
    pose: impl Fn(usize, Vector3<f64>) -> (nalgebra::Matrix3<f64>, Vector3<f64>),
) -> Vec<PathBuf> {
    let (cols, rows, square) = SYNTH_BOARD;
    let centre = Vector3::new(4.0 * square, 2.5 * square, 0.0);
    (0..SYNTH_VIEWS)
        .map(|k| {
            let (r, t) = pose(k, centre);
            let p = dir.join(&format!("board{k:02}.png"));
            write_image(
                &render_board(truth, &r, &t, cols, rows, square, k as u64),
                &p,
            )
            .expect("write");
            p
        })
        .collect()
}

/// A fisheye of about 165 degrees calibrated with a model that cannot follow it (radtan, the
/// paper's division): the camera is written, exit 0, but stderr warns that the fit is poor and
/// names its worst views (a fit at 1.3 px RMS with fx 14% off and cx 91 px off said nothing). The
/// equidistant model fits the same views (from Zhang's pinhole start alone it stayed at 2.4 px,
/// fx 11x off).
#[test]
fn a_model_that_cannot_follow_the_lens_is_warned_of() {
    let truth = Camera::new(
        640,
        480,
        275.0,
        275.0,
        321.0,
        239.0,
        Distortion::Equidistant {
            coefficients: [0.0; 4],
        },
    )
    .expect("camera");
    let dir = TempDir::new("fisheye_misfit");
    // Boards around the axis, their centres up to 55 degrees off it, each turned most of the way
    // to face the camera, so that their outer corners reach 75-80 degrees.
    let files = write_boards(&dir, &truth, |k, centre| {
        let a = k as f64;
        let (phi, alpha) = (a * 2.4, [0.0, 0.6, 0.85, 0.95][k % 4]);
        let r = rot_z(phi) * rot_y(0.8 * alpha) * rot_z(0.3 * a - phi);
        let c = Vector3::new(
            alpha.sin() * phi.cos(),
            alpha.sin() * phi.sin(),
            alpha.cos(),
        ) * 0.3;
        (r, c - r * centre)
    });
    for model in ["radtan", "division"] {
        let out = dir.join(&format!("{model}.json"));
        let run = Cmd::calibrate_camera(dir.path(), "9x6", "0.03", &out, &files)
            .flag("--model", model)
            .ok();
        let stderr = String::from_utf8_lossy(&run.stderr);
        let stdout = String::from_utf8_lossy(&run.stdout);
        eprintln!("{model}: {stdout}{stderr}");
        assert!(out.exists(), "{model}: camera written");
        let warning = stderr
            .lines()
            .find(|l| l.starts_with("warning: "))
            .unwrap_or_else(|| panic!("{model}: no warning: {stderr}"));
        assert!(
            warning.contains(&format!("the {model} model poorly"))
                && warning.contains("board0")
                && warning.contains("--model equidistant"),
            "{warning}"
        );
    }
    // The model it names fits the same views, without a warning.
    let out = dir.join("equidistant.json");
    let run = Cmd::calibrate_camera(dir.path(), "9x6", "0.03", &out, &files)
        .flag("--model", "equidistant")
        .ok();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!stderr.contains("warning"), "{stderr}");
    let cam = io::read_camera(&out).expect("camera");
    assert!(
        ((cam.fx - truth.fx) / truth.fx).abs() < SYNTH_FOCAL_TOLERANCE,
        "fx {}",
        cam.fx
    );
}

#[test]
fn synthetic_boards_recover_known_intrinsics() {
    let truth = Camera::new(
        640,
        480,
        560.0,
        555.0,
        330.0,
        245.0,
        Distortion::Division { lambda: -0.25 },
    )
    .expect("camera");
    let (cols, rows, square) = SYNTH_BOARD;
    let dir = TempDir::new("synthboard");
    let files = write_boards(&dir, &truth, |k, centre| {
        let a = k as f64;
        let r = rot_x((0.35 * (a * 1.3).sin()) + 0.05)
            * rot_y(0.35 * (a * 0.9).cos())
            * rot_z(0.2 * (a * 0.7).sin());
        let t = Vector3::new(
            0.01 * (a * 1.1).sin(),
            0.008 * (a * 0.5).cos(),
            0.55 + 0.1 * (a * 0.8).sin(),
        ) - r * centre;
        (r, t)
    });
    let cal =
        calibrate_from_boards(&files, cols, rows, square, LensModel::Division).expect("calibrate");
    let c = &cal.result.camera;
    eprintln!(
        "synthetic: found {}/10, rms {:.3}, fx {:.2} fy {:.2} cx {:.2} cy {:.2} lambda {:.4}",
        cal.result.per_view.len(),
        cal.result.rms_px,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        c.distortion.lambda()
    );
    assert_eq!(
        cal.result.per_view.len(),
        10,
        "every board found: {:?}",
        cal.not_found
    );
    assert!(
        ((c.fx - truth.fx) / truth.fx).abs() < SYNTH_FOCAL_TOLERANCE,
        "fx {}",
        c.fx
    );
    assert!(
        ((c.fy - truth.fy) / truth.fy).abs() < SYNTH_FOCAL_TOLERANCE,
        "fy {}",
        c.fy
    );
    assert!((c.cx - truth.cx).abs() < SYNTH_PRINCIPAL_PX, "cx {}", c.cx);
    assert!((c.cy - truth.cy).abs() < SYNTH_PRINCIPAL_PX, "cy {}", c.cy);
    assert!(
        (c.distortion.lambda() - truth.distortion.lambda()).abs() < SYNTH_LAMBDA,
        "lambda {}",
        c.distortion.lambda()
    );
    // The reported uncertainties cover the errors (within 4 sigma).
    let std = cal.result.std;
    for (err, sd, what) in [
        (c.fx - truth.fx, std[0], "fx"),
        (c.cx - truth.cx, std[2], "cx"),
    ] {
        assert!(
            err.abs() <= 4.0 * sd + 0.2,
            "{what}: error {err} vs std {sd}"
        );
    }
}

#[test]
fn opencv_files_import_with_a_fitted_lambda() {
    let dir = TempDir::new("import");
    for f in ["left.yml", "left.json"] {
        let out = dir.join(&format!("{f}.cam.json"));
        // One lambda is 31.9 px from the file's radtan model in the corners: refused by default,
        // written when the user accepts that much.
        Cmd::import_camera(dir.path(), assets().join("opencv").join(f), &out)
            .flag("--fit", "division")
            .fails(&[f, "31.863 px", "--max-disagreement 1 px"]);
        assert!(!out.exists());
        let run = Cmd::import_camera(dir.path(), assets().join("opencv").join(f), &out)
            .flag("--fit", "division")
            .flag("--max-disagreement", "32")
            .ok();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(stdout.contains("largest disagreement"), "{stdout}");
        let cam = io::read_camera(&out).expect("camera");
        assert!((cam.fx - OPENCV_LEFT[0]).abs() < 1e-3 && (cam.cy - OPENCV_LEFT[3]).abs() < 1e-3);
        let l = cam.distortion.lambda();
        assert!((-0.35..-0.2).contains(&l), "lambda {l}");
    }
    // Bad files name what is wrong.
    let missing = dir.write(
        "bad.yml",
        "%YAML:1.0\nimage_width: 640\nimage_height: 480\n",
    );
    Cmd::import_camera(dir.path(), &missing, dir.join("x.json"))
        .fails(&["bad.yml", "camera_matrix"]);
    let short = dir.write(
        "short.json",
        r#"{"image_width": 640, "image_height": 480, "camera_matrix": [1, 0, 0, 0, 1, 0, 0, 0], "distortion_coefficients": [0, 0, 0, 0]}"#,
    );
    Cmd::import_camera(dir.path(), &short, dir.join("x.json")).fails(&["short.json", "9 numbers"]);
    assert!(!dir.join("x.json").exists());
}

#[test]
fn views_without_a_board_are_named_and_bad_settings_refused() {
    let dir = TempDir::new("noboard");
    let mut files: Vec<PathBuf> = views("left").into_iter().take(5).collect();
    // A view with no board at all (same size).
    let mut blank = Image::new(640, 480, PixelFormat::Gray8);
    blank.data.fill(128);
    let b = dir.join("blank.png");
    write_image(&blank, &b).expect("write");
    files.push(b.clone());
    let out = dir.join("cam.json");
    let run = Cmd::calibrate_camera(dir.path(), "9x6", "0.025", &out, &files).ok();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("blank.png") && stderr.contains("no 9x6 board"),
        "{stderr}"
    );
    // Too few boards.
    Cmd::calibrate_camera(
        dir.path(),
        "9x6",
        "0.025",
        dir.join("c2.json"),
        [&b, &files[0]],
    )
    .fails(&["found in 1 of 2"]);
    Cmd::calibrate_camera(dir.path(), "9x6", "0", &out, [&files[0]]).fails(&["--square"]);
    Cmd::calibrate_camera(dir.path(), "nine", "0.025", &out, [&files[0]]).fails(&["--board"]);
    // An image of another size, given first: it is the one named, not the views after it.
    let odd = dir.join("odd.png");
    write_image(&Image::new(868, 600, PixelFormat::Gray8), &odd).expect("write");
    let mixed: Vec<&PathBuf> = std::iter::once(&odd).chain(&files[..5]).collect();
    Cmd::calibrate_camera(dir.path(), "9x6", "0.025", dir.join("c3.json"), mixed)
        .fails(&["odd.png", "is 868x600 but 5 of the 6 images are 640x480"]);
    assert!(!dir.join("c3.json").exists());
}

/// An OpenCV `FileStorage` YAML file with the given camera matrix data (row-major).
fn opencv_yaml(k: &str) -> String {
    format!(
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {k} ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\n"
    )
}

/// The same as OpenCV `FileStorage` JSON.
fn opencv_json(k: &str) -> String {
    let k: Vec<&str> = k
        .split(',')
        .map(|t| t.trim().trim_end_matches('.'))
        .collect();
    let k = k.join(", ");
    format!(
        r#"{{"image_width": 640, "image_height": 480, "camera_matrix": {{"type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d", "data": [{k}]}}, "distortion_coefficients": {{"type_id": "opencv-matrix", "rows": 1, "cols": 5, "dt": "d", "data": [-0.1, 0.01, 0, 0, 0]}}}}"#
    )
}

#[test]
fn import_camera_refuses_skew_a_k22_other_than_1_and_duplicated_keys() {
    use plumbline::intrinsics::opencv::{fit_division, opencv_from_str};
    let good = "500., 0., 320., 0., 500., 240., 0., 0., 1.";
    for (name, text) in [("k.yml", opencv_yaml(good)), ("k.json", opencv_json(good))] {
        let cal = opencv_from_str(&text, Path::new(name)).expect(name);
        assert_eq!(cal.k[(0, 0)], 500.0);
        fit_division(&cal).expect("imports");
    }
    // K[2][2] other than 1: OpenCV ignores it (fx, fy, cx, cy as they stand), a projective
    // reading divides by it: two cameras, so refused, naming the entry.
    let scaled = "1000., 0., 640., 0., 1000., 480., 0., 0., 2.";
    for (name, text) in [
        ("s.yml", opencv_yaml(scaled)),
        ("s.json", opencv_json(scaled)),
    ] {
        let e = opencv_from_str(&text, Path::new(name))
            .expect_err(name)
            .to_string();
        assert!(e.contains("K[2][2] = 2 is not 1"), "{name}: {e}");
    }
    // Skew, a non-zero K[1][0] or bottom row, a zero K[2][2]: refused, naming the key.
    for (bad, needle) in [
        ("500., 3.5, 320., 0., 500., 240., 0., 0., 1.", "skew"),
        ("500., 0., 320., 2., 500., 240., 0., 0., 1.", "K[1][0]"),
        (
            "500., 0., 320., 0., 500., 240., 0.001, 0., 1.",
            "bottom row",
        ),
        ("500., 0., 320., 0., 500., 240., 0., 0., 0.", "K[2][2]"),
    ] {
        for (name, text) in [("b.yml", opencv_yaml(bad)), ("b.json", opencv_json(bad))] {
            let e = opencv_from_str(&text, Path::new(name))
                .expect_err(bad)
                .to_string();
            assert!(
                e.contains(name) && e.contains("camera_matrix") && e.contains(needle),
                "{bad}: {e}"
            );
        }
    }
    // A calibration built in code is checked too.
    let mut cal = opencv_from_str(&opencv_yaml(good), Path::new("k.yml")).expect("good");
    cal.k[(0, 1)] = 2.0;
    let e = fit_division(&cal).expect_err("skewed").to_string();
    assert!(e.contains("skew"), "{e}");
    // Duplicated keys: refused in YAML and in JSON, naming the key (never first- or last-wins).
    let yaml = opencv_yaml(good);
    let twice = format!("{yaml}camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 900., 0., 320., 0., 900., 240., 0., 0., 1. ]\n");
    let e = opencv_from_str(&twice, Path::new("d.yml"))
        .expect_err("two camera matrices")
        .to_string();
    assert!(e.contains("d.yml") && e.contains("`camera_matrix`"), "{e}");
    let width_twice = yaml.replacen(
        "image_width: 640\n",
        "image_width: 640\nimage_width: 1280\n",
        1,
    );
    let e = opencv_from_str(&width_twice, Path::new("d.yml"))
        .expect_err("two widths")
        .to_string();
    assert!(e.contains("`image_width`"), "{e}");
    let data_twice = yaml.replacen("   dt: d\n", "   dt: d\n   data: [ 1, 2, 3 ]\n", 1);
    let e = opencv_from_str(&data_twice, Path::new("d.yml"))
        .expect_err("two data lists")
        .to_string();
    assert!(e.contains("camera_matrix") && e.contains("data"), "{e}");
    let json = opencv_json(good).replacen(
        r#""image_width": 640,"#,
        r#""image_width": 640, "image_width": 1280,"#,
        1,
    );
    let e = opencv_from_str(&json, Path::new("d.json"))
        .expect_err("two widths")
        .to_string();
    assert!(e.contains("d.json") && e.contains("`image_width`"), "{e}");
    // Through the tool: one line naming the file.
    let dir = TempDir::new("skew");
    let f = dir.write(
        "skew.yml",
        &opencv_yaml("500., 3.5, 320., 0., 500., 240., 0., 0., 1."),
    );
    Cmd::import_camera(dir.path(), &f, dir.join("cam.json")).fails(&[
        "skew.yml",
        "camera_matrix",
        "skew",
    ]);
    assert!(!dir.join("cam.json").exists());
}

#[test]
fn implausible_square_sizes_are_refused_before_any_work() {
    use plumbline::intrinsics::{MAX_SQUARE_M, MIN_SQUARE_M};
    // No image exists: the square is refused before any is read.
    let files = [PathBuf::from("/no/such/board.png")];
    for (square, text) in [
        (1e300, "1e300"),
        (1e20, "1e20"),
        (11.0, "11"),
        (5e-5, "5e-5"),
        (1e-9, "1e-9"),
        (0.0, "0"),
        (-0.025, "-0.025"),
        (f64::NAN, "NaN"),
    ] {
        match calibrate_from_boards(&files, 9, 6, square, LensModel::Division) {
            Err(plumbline::Error::Setting { field, message }) => {
                assert_eq!(field, "square", "{message}");
                assert!(message.contains(text), "names the value {text}: {message}");
            }
            other => panic!("square {square}: {other:?}"),
        }
    }
    for square in [MIN_SQUARE_M, 0.025, MAX_SQUARE_M] {
        let e = calibrate_from_boards(&files, 9, 6, square, LensModel::Division)
            .expect_err("no such image");
        assert!(e.to_string().contains("board.png"), "{square}: {e}");
    }
    let dir = TempDir::new("square");
    let start = std::time::Instant::now();
    Cmd::calibrate_camera(
        dir.path(),
        "9x6",
        "1e300",
        dir.join("cam.json"),
        views("left"),
    )
    .fails(&["--square", "1e300"]);
    Cmd::calibrate_camera(
        dir.path(),
        "9x6",
        "1e20",
        dir.join("cam.json"),
        views("left"),
    )
    .fails(&["--square", "1e20"]);
    assert!(start.elapsed().as_secs() < 20, "{:?}", start.elapsed());
    assert!(!dir.join("cam.json").exists());
}

/// OpenCV 5.1 on the sample views, `[RMS px over all corners, fx, fy, cx, cy]`, measured by
/// `benches/opencv_calibrate.py` (its docstring gives the commands): `cv2.calibrateCamera` with its
/// default five coefficients (k1, k2, p1, p2, k3), `CALIB_RATIONAL_MODEL` (eight) and
/// `cv2.fisheye.calibrate`, fed exactly the corners `calibrate-camera` finds (written by the
/// `board_corners` example, passed as float64), so both tools fit the same points; the RMS is
/// OpenCV's returned value,
/// recomputed with `projectPoints` as `sqrt(sum |e_i|^2 / N)` over all N corners, the statistic of
/// `rms_reprojection_px`. Re-measured with zune-jpeg 0.5.17, whose decode of these views equals
/// libjpeg's (`djpeg`) exactly (0.5.15 was one level off at 0.7% of the pixels: RMS 3e-5 px lower).
const OPENCV_SAME_CORNERS: [(&str, &str, [f64; 5]); 6] = [
    (
        "left",
        "radtan",
        [0.200774638, 532.7127, 532.8450, 342.3535, 233.9305],
    ),
    (
        "right",
        "radtan",
        [0.214277953, 537.2027, 536.7346, 327.5241, 248.8492],
    ),
    (
        "left",
        "radtan8",
        [0.199512169, 532.3401, 532.4649, 342.3191, 233.9156],
    ),
    (
        "right",
        "radtan8",
        [0.213869331, 537.0491, 536.5859, 327.5532, 248.8630],
    ),
    (
        "left",
        "equidistant",
        [0.208333231, 532.2522, 532.6197, 342.2984, 233.3293],
    ),
    (
        "right",
        "equidistant",
        [0.218024363, 536.3595, 535.9358, 327.3394, 248.9163],
    ),
];

/// OpenCV 5.1 `calibrateCamera` (five coefficients) on its own corners: `findChessboardCorners` +
/// `cornerSubPix` with `winSize` (5, 5), `[RMS, fx, fy, cx, cy]` (the same script). With the
/// `winSize` (11, 11) of OpenCV's samples (`OPENCV_LEFT`, `OPENCV_RIGHT`: RMS 0.409 and 0.459 px)
/// the 23 px window reaches past neighbouring corners where the board is small in the frame, some
/// corners move 3 to 6 px, and fx comes out 0.6% (left) and 1.0% (right) longer; with (5, 5)
/// OpenCV's corners agree with plumbline's to 0.03-0.05 px RMS per view.
const OPENCV_OWN_CORNERS_RADTAN: [(&str, [f64; 5]); 2] = [
    ("left", [0.195431, 532.8269, 532.9457, 342.4871, 233.8562]),
    ("right", [0.207029, 537.4527, 536.9687, 327.5863, 248.8822]),
];

/// The radtan fit's focal lengths agree with OpenCV's to this (relative).
const RADTAN_FOCAL_TOLERANCE: f64 = 0.003;
/// ... and its principal point to this, pixels.
const RADTAN_PRINCIPAL_PX: f64 = 1.0;
/// The RMS may exceed OpenCV's on the same corners by this (the constants' rounding to nine
/// decimals), pixels. Measured: the two agree to 1e-14 px.
const RMS_ROUNDING_PX: f64 = 1e-9;
/// Where OpenCV's rational or fisheye fit folds over the image's corners (left views: its model is
/// not one-to-one there, which plumbline refuses), plumbline's best one-to-one fit may exceed its
/// RMS by this, pixels.
const FOLDED_FIT_RMS_PX: f64 = 0.002;

/// Runs `calibrate-camera --model MODEL` on one side's views: the camera, the camera file as JSON,
/// its RMS and stdout.
fn calibrate_model(side: &str, model: &str) -> (Camera, serde_json::Value, f64, String) {
    let dir = TempDir::new(&format!("{side}-{model}"));
    let out = dir.join("camera.json");
    let run = Cmd::calibrate_camera(dir.path(), "9x6", "0.025", &out, views(side))
        .flag("--model", model)
        .ok();
    let cam = io::read_camera(&out).expect("a valid (one-to-one) camera file");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("read")).expect("json");
    let rms = v["rms_reprojection_px"].as_f64().expect("rms");
    assert_eq!(
        v["views"].as_array().expect("views").len(),
        13,
        "all boards"
    );
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    eprintln!(
        "{side} {model}: rms {rms:.6} fx {:.4} fy {:.4} cx {:.4} cy {:.4} {:?}",
        cam.fx,
        cam.fy,
        cam.cx,
        cam.cy,
        cam.distortion.coefficients()
    );
    (cam, v, rms, stdout)
}

fn assert_near(side: &str, what: &str, cam: &Camera, want: &[f64; 5]) {
    for (got, w, name) in [(cam.fx, want[1], "fx"), (cam.fy, want[2], "fy")] {
        assert!(
            ((got - w) / w).abs() <= RADTAN_FOCAL_TOLERANCE,
            "{side}: {name} {got} vs {what} {w}"
        );
    }
    for (got, w, name) in [(cam.cx, want[3], "cx"), (cam.cy, want[4], "cy")] {
        assert!(
            (got - w).abs() <= RADTAN_PRINCIPAL_PX,
            "{side}: {name} {got} vs {what} {w}"
        );
    }
}

fn reference(side: &str, model: &str) -> [f64; 5] {
    OPENCV_SAME_CORNERS
        .iter()
        .find(|(s, m, _)| *s == side && *m == model)
        .map(|(_, _, r)| *r)
        .expect("a reference")
}

#[test]
fn radtan_matches_opencv_calibrate_camera() {
    for (side, own) in OPENCV_OWN_CORNERS_RADTAN {
        let (cam, v, rms, stdout) = calibrate_model(side, "radtan");
        let same = reference(side, "radtan");
        assert_near(side, "OpenCV (same corners)", &cam, &same);
        assert_near(side, "OpenCV (its own corners)", &cam, &own);
        assert!(
            rms <= same[0] + RMS_ROUNDING_PX,
            "{side}: RMS {rms} vs OpenCV's {} on the same corners",
            same[0]
        );
        // OpenCV's standard model: five coefficients, each with its standard deviation.
        assert!(
            matches!(cam.distortion, Distortion::RadTan { count: 5, .. }),
            "{:?}",
            cam.distortion
        );
        for name in ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"] {
            let sd = v["std"][name].as_f64().unwrap_or(f64::NAN);
            assert!(sd.is_finite() && sd > 0.0, "{side}: std of {name}: {sd}");
        }
        assert!(v["std"].get("lambda").is_none(), "{}", v["std"]);
        let summary = stdout.lines().next().unwrap_or_default();
        assert!(
            summary.contains("radtan model: k1 ")
                && summary.contains("k3 ")
                && !summary.contains("lambda"),
            "{summary}"
        );
    }
}

#[test]
fn rational_and_fisheye_models_fit_the_views() {
    for side in ["left", "right"] {
        let (_, _, radtan_rms, _) = calibrate_model(side, "radtan");
        for (model, names) in [
            (
                "radtan8",
                &["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"][..],
            ),
            ("equidistant", &["k1", "k2", "k3", "k4"][..]),
        ] {
            let (cam, v, rms, stdout) = calibrate_model(side, model);
            let same = reference(side, model);
            assert!(
                rms <= same[0] + FOLDED_FIT_RMS_PX,
                "{side} {model}: RMS {rms} vs OpenCV's {}",
                same[0]
            );
            assert_near(side, "OpenCV (same corners)", &cam, &same);
            match (model, cam.distortion) {
                ("radtan8", Distortion::RadTan { count: 8, .. }) => {
                    // It starts from the five-coefficient fit: never worse.
                    assert!(rms <= radtan_rms + 1e-9, "{side}: {rms} vs {radtan_rms}");
                }
                ("equidistant", Distortion::Equidistant { .. }) => {}
                other => panic!("{side}: {other:?}"),
            }
            for name in names.iter().chain(&["fx", "fy", "cx", "cy"]) {
                assert!(v["std"][*name].is_f64(), "{side} {model}: std {name}");
            }
            let summary = stdout.lines().next().unwrap_or_default();
            assert!(
                summary.contains(&format!("{model} model: k1 ")) && !summary.contains("lambda"),
                "{summary}"
            );
        }
    }
}

#[test]
fn an_unknown_lens_model_is_refused_in_one_line() {
    let dir = TempDir::new("badmodel");
    let out = dir.join("cam.json");
    let start = std::time::Instant::now();
    for bad in ["fisheye", "", "radtan5"] {
        Cmd::calibrate_camera(dir.path(), "9x6", "0.025", &out, views("left"))
            .flag("--model", bad)
            .fails(&[
                "--model",
                &format!("{bad:?}"),
                "division, radtan, radtan8, equidistant",
            ]);
    }
    // Refused before any image is read.
    assert!(start.elapsed().as_secs() < 5, "{:?}", start.elapsed());
    assert!(!out.exists());
    // The name is case-insensitive, and division stays the default.
    let run = Cmd::calibrate_camera(dir.path(), "9x6", "0.025", &out, views("left"))
        .flag("--model", "Division")
        .ok();
    let summary = String::from_utf8_lossy(&run.stdout);
    assert!(summary.contains("division model: lambda -0.3"), "{summary}");
}

/// A board size one short along a side (8x6 or 9x5 for the 9x6 board) would be found inside the
/// real board in every view with a healthy RMS and a fit of fewer corners: refused, naming the
/// larger grid. The right size, either way round, is taken; a photo given twice is refused.
#[test]
fn a_board_size_smaller_than_the_photographed_board_is_refused() {
    let dir = TempDir::new("board_size");
    let left = views("left");
    for board in ["8x6", "9x5"] {
        let out = dir.join(&format!("{board}.json"));
        Cmd::calibrate_camera(dir.path(), board, "0.025", &out, &left)
            .fails(&["the board photographed is larger", "9x6 grid"]);
        assert!(!out.exists());
    }
    Cmd::calibrate_camera(dir.path(), "6x9", "0.025", dir.join("ok.json"), &left).ok();
    let mut twice = left.clone();
    twice.push(left[0].clone());
    Cmd::calibrate_camera(dir.path(), "9x6", "0.025", dir.join("twice.json"), &twice)
        .fails(&["two images of one name (or one image twice)"]);
}

/// Board corners seen by an equidistant fisheye (`fx = fy = f`, 800 x 600, OpenCV's `fisheye`
/// projection written out here, since a camera beyond plumbline's 85° is no `Camera`), in 12
/// views spread over the frame as a user would hold the board, with 0.1 px of corner noise.
fn fisheye_views(f: f64, k: [f64; 4], seed: u64) -> Vec<plumbline::intrinsics::zhang::BoardView> {
    let (w, h, cx, cy) = (800.0, 600.0, 398.0, 303.0);
    let (cols, rows, square) = (9, 6, 0.025);
    let board: Vec<Vector2<f64>> = (0..rows)
        .flat_map(|y| (0..cols).map(move |x| Vector2::new(x as f64 * square, y as f64 * square)))
        .collect();
    let mut rng = plumbline::synth::Rng::new(seed);
    let mut uniform = |a: f64, b: f64| rng.range(a, b);
    let mut views = Vec::new();
    while views.len() < 12 {
        let r = rot_x(uniform(-0.6, 0.6)) * rot_y(uniform(-0.6, 0.6)) * rot_z(uniform(-0.4, 0.4));
        let z = uniform(0.18, 0.45);
        let centre = Vector3::new(4.0 * square, 2.5 * square, 0.0);
        let t = Vector3::new(
            uniform(-0.4, 0.4) * z * w / f,
            uniform(-0.4, 0.4) * z * h / f,
            z,
        ) - r * centre;
        let pixels: Vec<Vector2<f64>> = board
            .iter()
            .map(|b| {
                let p = r * Vector3::new(b.x, b.y, 0.0) + t;
                let rho = p.x.hypot(p.y);
                let theta = rho.atan2(p.z);
                let t2 = theta * theta;
                let theta_d = theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                let s = if rho > 0.0 { theta_d / rho } else { 1.0 / p.z };
                Vector2::new(
                    f * s * p.x + cx + 0.1 * uniform(-1.7, 1.7),
                    f * s * p.y + cy + 0.1 * uniform(-1.7, 1.7),
                )
            })
            .collect();
        let inside = pixels
            .iter()
            .all(|p| p.x > 5.0 && p.y > 5.0 && p.x < w - 6.0 && p.y < h - 6.0);
        if inside {
            views.push(plumbline::intrinsics::zhang::BoardView {
                name: format!("v{:02}", views.len()),
                board: board.clone(),
                pixels,
            });
        }
    }
    views
}

/// A fisheye whose image corners lie beyond the 85° a levelled view holds (f = 280 on 800 x 600:
/// about 102° there) cannot be a plumbline camera. Fitted inside the limit it came out with less
/// than half its focal length and exit 0; it is refused, naming the focal length the views fit.
/// The same lens at f = 420 (corners at 68°) calibrates, its focal length within
/// `SYNTH_FOCAL_TOLERANCE`.
#[test]
fn a_fisheye_wider_than_a_levelled_view_is_refused_not_shrunk() {
    use plumbline::intrinsics::zhang::calibrate_intrinsics;
    let k = [0.02, -0.01, 0.004, -0.001];
    let err = calibrate_intrinsics(
        &fisheye_views(280.0, k, 7),
        800,
        600,
        LensModel::Equidistant,
    )
    .expect_err("a lens wider than a pinhole view")
    .to_string();
    eprintln!("{err}");
    assert!(err.contains("cannot use"), "{err}");
    let fitted: f64 = err
        .split("fit fx=")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.parse().ok())
        .expect("the fitted fx in the message");
    assert!(((fitted - 280.0) / 280.0).abs() < 0.02, "fx {fitted}");
    let cal = calibrate_intrinsics(
        &fisheye_views(420.0, k, 7),
        800,
        600,
        LensModel::Equidistant,
    )
    .expect("a fisheye within 85°");
    let c = cal.camera;
    eprintln!(
        "f = 420: fx {:.2} fy {:.2} rms {:.3}",
        c.fx, c.fy, cal.rms_px
    );
    assert!(
        ((c.fx - 420.0) / 420.0).abs() < SYNTH_FOCAL_TOLERANCE,
        "fx {}",
        c.fx
    );
    assert!(
        ((c.fy - 420.0) / 420.0).abs() < SYNTH_FOCAL_TOLERANCE,
        "fy {}",
        c.fy
    );
}

/// A matrix whose `dt` is an integer type reads in OpenCV as integers (`dt: i` with 536.07 is
/// 536; `dt: u` clips to 255): refused where the numbers do not fit the type (plumbline read the
/// decimals, OpenCV another camera), in YAML, flow-style YAML, XML and JSON; accepted where they do.
#[test]
fn a_matrix_whose_dt_cannot_hold_its_numbers_is_refused() {
    use plumbline::intrinsics::opencv::opencv_from_str;
    let k = "536.07, 0., 342.37, 0., 536.02, 235.54, 0., 0., 1.";
    let with_dt = |dt: &str, k: &str| opencv_yaml(k).replacen("dt: d", &format!("dt: {dt}"), 1);
    let flow = format!(
        "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: {{rows: 3, cols: 3, dt: i, data: [{k}]}}\ndistortion_coefficients: [-0.1, 0.01, 0., 0., 0.]\n"
    );
    let xml = format!(
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>640</image_width>\n<image_height>480</image_height>\n<camera_matrix type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>i</dt><data>{}</data></camera_matrix>\n<distortion_coefficients type_id=\"opencv-matrix\"><rows>1</rows><cols>5</cols><dt>d</dt><data>-0.1 0.01 0. 0. 0.</data></distortion_coefficients>\n</opencv_storage>\n",
        k.replace(',', " ")
    );
    let json = opencv_json(k).replacen("\"dt\": \"d\"", "\"dt\": \"i\"", 1);
    for (name, text) in [
        ("i.yml", with_dt("i", k)),
        ("u.yml", with_dt("u", k)),
        ("flow.yml", flow),
        ("i.xml", xml),
        ("i.json", json),
    ] {
        let e = refused(name, &text);
        assert!(
            e.contains("an integer type") && e.contains("536.07"),
            "{name}: {e}"
        );
    }
    let whole = "500., 0., 320., 0., 500., 240., 0., 0., 1.";
    let cal = opencv_from_str(&with_dt("i", whole), Path::new("whole.yml")).expect("whole");
    assert_eq!(cal.k[(0, 2)], 320.0);
    let e = opencv_from_str(&with_dt("u", whole), Path::new("u.yml"))
        .expect_err("500 over a byte")
        .to_string();
    assert!(e.contains("holds 500"), "{e}");
    let e = opencv_from_str(&with_dt("q", whole), Path::new("q.yml"))
        .expect_err("no type")
        .to_string();
    assert!(e.contains("no OpenCV element type"), "{e}");
}

/// The three OpenCV formats read alike: a `cv::Size` saved as `image_size` in place of
/// `image_width` / `image_height` (JSON read it, YAML and XML refused it), and a file under other
/// names lists the keys it holds in every format (YAML only did).
#[test]
fn the_opencv_formats_read_image_size_and_name_the_keys_held_alike() {
    use plumbline::intrinsics::opencv::opencv_from_str;
    let k = "500., 0., 320., 0., 500., 240., 0., 0., 1.";
    let yaml = opencv_yaml(k).replace(
        "image_width: 640\nimage_height: 480\n",
        "image_size: [ 640, 480 ]\n",
    );
    let xml = format!(
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_size>640 480</image_size>\n<camera_matrix type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>d</dt><data>{}</data></camera_matrix>\n<distortion_coefficients type_id=\"opencv-matrix\"><rows>1</rows><cols>5</cols><dt>d</dt><data>-0.1 0.01 0. 0. 0.</data></distortion_coefficients>\n</opencv_storage>\n",
        k.replace(',', " ")
    );
    let json = opencv_json(k).replace(
        r#""image_width": 640, "image_height": 480"#,
        r#""image_size": [640, 480]"#,
    );
    // Python's `fs.write("image_size", (640, 480))` writes a 2x1 opencv-matrix (refused in YAML
    // and JSON before, read in XML).
    let yaml_matrix = opencv_yaml(k).replace(
        "image_width: 640\nimage_height: 480\n",
        "image_size: !!opencv-matrix\n   rows: 2\n   cols: 1\n   dt: d\n   data: [ 640., 480. ]\n",
    );
    let xml_matrix = xml.replace(
        "<image_size>640 480</image_size>",
        "<image_size type_id=\"opencv-matrix\"><rows>2</rows><cols>1</cols><dt>d</dt><data>640. 480.</data></image_size>",
    );
    let json_matrix = opencv_json(k).replace(
        r#""image_width": 640, "image_height": 480"#,
        r#""image_size": {"type_id": "opencv-matrix", "rows": 2, "cols": 1, "dt": "d", "data": [640.0, 480.0]}"#,
    );
    for (name, text) in [
        ("s.yml", &yaml),
        ("s.xml", &xml),
        ("s.json", &json),
        ("m.yml", &yaml_matrix),
        ("m.xml", &xml_matrix),
        ("m.json", &json_matrix),
    ] {
        assert!(!text.contains("image_width"), "{name}");
        let cal = opencv_from_str(text, Path::new(name)).expect(name);
        assert_eq!(cal.size, (640, 480), "{name}");
    }
    // A matrix as nested lists must be rectangular in YAML as in JSON: nine numbers in ragged rows
    // (read in order, every number after the short row would shift) are refused, as is a block
    // sequence of ragged rows.
    let nested = |rows: &str| {
        yaml.replace(
            &format!("camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {k} ]\n"),
            &format!("camera_matrix: {rows}\n"),
        )
    };
    let square = nested("[[500., 0., 320.], [0., 500., 240.], [0., 0., 1.]]");
    assert_eq!(
        opencv_from_str(&square, Path::new("sq.yml"))
            .expect("square")
            .size,
        (640, 480)
    );
    for rows in [
        "[[500., 0.], [320., 0., 500., 240.], [0., 0., 1.]]",
        "\n  - [500., 0.]\n  - [320., 0., 500., 240.]\n  - [0., 0., 1.]",
    ] {
        let e = refused("ragged.yml", &nested(rows));
        assert!(
            e.contains("camera_matrix")
                && e.contains("a ragged matrix: a row holds 4 number(s) but the first holds 2"),
            "{e}"
        );
    }
    let renamed = |t: &str| t.replace("camera_matrix", "cameraMatrix");
    for (name, text) in [
        ("n.yml", renamed(&yaml)),
        ("n.xml", renamed(&xml)),
        ("n.json", renamed(&json)),
    ] {
        let e = refused(name, &text);
        assert!(
            e.contains("missing key `camera_matrix`") && e.contains("cameraMatrix"),
            "{name}: {e}"
        );
    }
}

/// The error of reading the OpenCV file `name` of `text`, which must fail.
fn refused(name: &str, text: &str) -> String {
    plumbline::intrinsics::opencv::opencv_from_str(text, Path::new(name))
        .expect_err(name)
        .to_string()
}
