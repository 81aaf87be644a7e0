//! `plumbline correct` and `plumbline warp` on real files: a rendered tilted scene whose plumb lines
//! must come out vertical, a golden image, batches, and every bad input the commands must refuse.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector2, Vector3};
use plumbline::backend::ADAPTER_NAME_VARIABLE;
use plumbline::geometry::{Camera, Distortion, Reading};
use plumbline::image::{read_image, write_image, Image, PixelFormat};
use plumbline::io;
use plumbline::render::StripeWall;
use plumbline::synth;

use crate::util::{assert_clean_failure, plumbline, png_chunk, Cmd, TempDir};

/// Plumb lines after correction: |dx| at most this fraction of their length.
const VERTICAL_TOLERANCE: f64 = 1e-3;
/// Golden image comparison: mean absolute difference and largest difference, levels.
const GOLDEN_MEAN_TOLERANCE: f64 = 0.05;
const GOLDEN_MAX_TOLERANCE: f64 = 1.0;

pub(crate) fn camera() -> Camera {
    Camera::new(
        640,
        480,
        560.0,
        560.0,
        322.0,
        236.0,
        Distortion::Division { lambda: -0.2 },
    )
    .expect("camera")
}

fn reading() -> Reading {
    Reading::new(4.5, -3.2).expect("reading")
}

pub(crate) fn write_calibration(dir: &TempDir, r_ic: &Matrix3<f64>) -> PathBuf {
    let rows: Vec<String> = (0..3)
        .map(|i| format!("[{}, {}, {}]", r_ic[(i, 0)], r_ic[(i, 1)], r_ic[(i, 2)]))
        .collect();
    dir.write(
        "calib.json",
        &format!(
            "{{\"R_ic\": [{}], \"covariance_rad2\": [[0,0,0],[0,0,0],[0,0,0]]}}",
            rows.join(", ")
        ),
    )
}

/// Wide lenses of the other models (those of `tests/data/opencv_lens_reference.json`): radtan with
/// 4, 5 (OpenCV's left sample calibration) and 8 coefficients at fx = 0.75 width, and an equidistant
/// fisheye of about 150 degrees across the diagonal.
fn wide_lenses() -> Vec<Camera> {
    let radtan = |c: &[f64]| Distortion::radtan(c).expect("radtan");
    [
        (480.0, radtan(&[-0.28, 0.09, 0.0012, -0.0008])),
        (
            536.07,
            radtan(&[-0.26509009, -0.04674442, 0.00183303, -0.00031469, 0.2523162]),
        ),
        (
            480.0,
            radtan(&[2.1, 0.45, 0.0011, -0.0007, 0.012, 2.45, 1.05, 0.06]),
        ),
        (
            300.0,
            Distortion::Equidistant {
                coefficients: [-0.013, 0.021, -0.011, 0.0023],
            },
        ),
    ]
    .into_iter()
    .map(|(f, d)| Camera::new(640, 480, f, f + 0.5, 321.5, 238.25, d).expect("wide lens"))
    .collect()
}

/// A rendered tilted frame plus its camera and calibration files.
fn scene(dir: &TempDir, format: PixelFormat) -> (PathBuf, PathBuf, PathBuf, StripeWall) {
    scene_with(dir, format, &camera())
}

/// [`scene`] through `cam`.
fn scene_with(
    dir: &TempDir,
    format: PixelFormat,
    cam: &Camera,
) -> (PathBuf, PathBuf, PathBuf, StripeWall) {
    let cam = *cam;
    let wall = StripeWall::default();
    let img = wall
        .render(&cam, &synth::system1_r_ic(), &reading(), format, 1)
        .expect("render");
    let frame = dir.join("frame.png");
    write_image(&img, &frame).expect("write frame");
    let cam_path = dir.join("camera.json");
    io::write_camera(&cam_path, &cam).expect("camera");
    (
        frame,
        cam_path,
        write_calibration(dir, &synth::system1_r_ic()),
        wall,
    )
}

fn gpu_expected() -> bool {
    std::env::var_os("PLUMBLINE_REQUIRE_GPU").is_some()
}

/// Corrected (output) pixel of the wall point (X_g, Z_g) through the reported homography.
fn corrected(
    cam: &Camera,
    wall: &StripeWall,
    h: &Matrix3<f64>,
    x_g: f64,
    z_g: f64,
) -> Option<Vector2<f64>> {
    let raw = wall
        .project(cam, &synth::system1_r_ic(), &reading(), x_g, z_g)
        .ok()??;
    if !cam.contains(&raw, 0.0) {
        return None;
    }
    let u = cam.undistort_pixel(&raw);
    let q = h * Vector3::new(u.x, u.y, 1.0);
    Some(Vector2::new(q.x / q.z, q.y / q.z))
}

/// Sub-pixel x of the edge in row `y` of `img` between x0 and x1: the centroid of the absolute
/// differences of neighbouring pixels (unbiased for a symmetrically blurred edge, whatever the
/// blur's width; a level crossing of the bilinear interpolation is biased where the edge is
/// magnified: 0.3 px on the wide radtan lens's levelled frame).
pub(crate) fn edge_centroid(img: &Image, y: u32, x0: u32, x1: u32) -> Option<f64> {
    let (mut sum, mut weighted) = (0.0, 0.0);
    for x in x0..x1 {
        let d = (img.sample(x + 1, y, 0) as f64 - img.sample(x, y, 0) as f64).abs();
        sum += d;
        weighted += d * (x as f64 + 0.5);
    }
    (sum > 0.0).then(|| weighted / sum)
}

/// Rows either side of a measured row whose edge positions are averaged: the renderer's 4 x 4
/// samples a pixel place an edge to a quarter of a raw pixel, which a wide lens's levelling
/// magnifies (row-to-row jitter of up to 0.1 px measured on the radtan lenses).
const EDGE_BAND_ROWS: u32 = 15;

/// Half-width of the window of an edge's centroid about its true position, pixels.
const EDGE_WINDOW_PX: f64 = 3.5;

/// The mean [`edge_centroid`] over rows `y - EDGE_BAND_ROWS ..= y + EDGE_BAND_ROWS`.
pub(crate) fn band_centroid(img: &Image, y: u32, x0: u32, x1: u32) -> Option<f64> {
    let xs: Vec<f64> = (y - EDGE_BAND_ROWS..=y + EDGE_BAND_ROWS)
        .filter_map(|r| edge_centroid(img, r, x0, x1))
        .collect();
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Sub-pixel x where row `y` of `img` crosses `level` between x0 and x1 (first crossing).
fn crossing(img: &Image, y: u32, x0: u32, x1: u32, level: f64) -> Option<f64> {
    for x in x0..x1 {
        let (a, b) = (img.sample(x, y, 0) as f64, img.sample(x + 1, y, 0) as f64);
        if (a - level) * (b - level) < 0.0 {
            return Some(x as f64 + (level - a) / (b - a));
        }
    }
    None
}

fn check_vertical(backend: &str, lens: &Camera) {
    let dir = TempDir::new("vertical");
    let (frame, cam, calib, wall) = scene_with(&dir, PixelFormat::Rgb8, lens);
    Cmd::correct(dir.path(), backend, &cam, &calib, "4.5,-3.2")
        .io(&frame, "levelled.png")
        .flag("--homography-out", "h.json")
        .ok();
    let h = io::read_homography(&dir.join("h.json")).expect("homography");
    // Geometry: true plumb lines through the reported homography.
    let mut checked = 0;
    for x_g in wall.edge_positions(12) {
        let (Some(top), Some(bottom)) = (
            corrected(lens, &wall, &h, x_g, 1.5),
            corrected(lens, &wall, &h, x_g, -1.5),
        ) else {
            continue;
        };
        let len = (top - bottom).norm();
        assert!(
            (top.x - bottom.x).abs() <= VERTICAL_TOLERANCE * len,
            "edge {x_g}: {top:?} {bottom:?}"
        );
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} plumb lines visible");
    // Image: each stripe edge lies at the same x on rows far apart.
    let img = read_image(&dir.join("levelled.png")).expect("output");
    let mid = 0.5 * 255.0;
    // Rows 300 px apart (a longer baseline than the sampling noise of a magnified edge needs).
    let (y1, y2) = (90, 390);
    let mut edges = 0;
    for x_g in wall.edge_positions(12) {
        let Some(p) = corrected(lens, &wall, &h, x_g, 0.0) else {
            continue;
        };
        if p.x < 20.0 || p.x > 620.0 {
            continue;
        }
        let (lo, hi) = ((p.x - 6.0) as u32, (p.x + 6.0) as u32);
        // Both rows must cross mid-level inside the window (one edge in it), then its position.
        if crossing(&img, y1, lo, hi, mid).is_none() || crossing(&img, y2, lo, hi, mid).is_none() {
            continue;
        }
        // The edge's own differences only: the fisheye's stripes are 7-8 px wide, so the window is
        // narrower than the crossing search's.
        let (lo, hi) = ((p.x - EDGE_WINDOW_PX) as u32, (p.x + EDGE_WINDOW_PX) as u32);
        let (Some(a), Some(b)) = (
            band_centroid(&img, y1, lo, hi),
            band_centroid(&img, y2, lo, hi),
        ) else {
            continue;
        };
        assert!(
            (a - b).abs() <= VERTICAL_TOLERANCE * (y2 - y1) as f64,
            "{:?}: edge {x_g}: x {a} vs {b}",
            lens.distortion
        );
        edges += 1;
    }
    assert!(edges >= 6, "only {edges} edges measured in the image");
}

#[test]
fn plumb_lines_are_vertical_after_correct_on_the_cpu() {
    check_vertical("cpu", &camera());
}

#[test]
fn plumb_lines_are_vertical_after_correct_on_the_gpu() {
    if gpu_expected() {
        check_vertical("gpu", &camera());
    }
}

#[test]
fn plumb_lines_are_vertical_after_correct_with_every_lens_model() {
    for lens in wide_lenses() {
        check_vertical("cpu", &lens);
        if gpu_expected() {
            check_vertical("gpu", &lens);
        }
    }
}

/// The corrected stripe scene against `assets/golden/`; `PLUMBLINE_REGENERATE=1` rewrites it from
/// the committed input frame (delete `assets/frames/stripes_tilted.png` to render that anew too).
#[test]
fn correct_matches_the_golden_image() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    let input = assets.join("frames/stripes_tilted.png");
    let golden = assets.join("golden/stripes_levelled.png");
    let dir = TempDir::new("golden");
    let cam = dir.join("camera.json");
    io::write_camera(&cam, &camera()).expect("camera");
    let calib = write_calibration(&dir, &synth::system1_r_ic());
    if std::env::var_os("PLUMBLINE_REGENERATE").is_some() && !input.exists() {
        let img = StripeWall {
            noise: 2.0,
            ..StripeWall::default()
        }
        .render(
            &camera(),
            &synth::system1_r_ic(),
            &reading(),
            PixelFormat::Gray8,
            3,
        )
        .expect("render");
        std::fs::create_dir_all(input.parent().expect("dir")).expect("mkdir");
        write_image(&img, &input).expect("write input");
    }
    let mut backends = vec!["cpu"];
    if gpu_expected() {
        backends.push("gpu");
    }
    for backend in backends {
        let out_path = dir.join(&format!("{backend}.png"));
        Cmd::correct(dir.path(), backend, &cam, &calib, "4°30',-3°12'")
            .io(&input, &out_path)
            .ok();
        if std::env::var_os("PLUMBLINE_REGENERATE").is_some() && backend == "cpu" {
            std::fs::create_dir_all(golden.parent().expect("dir")).expect("mkdir");
            std::fs::copy(&out_path, &golden).expect("regenerate golden");
        }
        let got = read_image(&out_path).expect("output");
        let want =
            read_image(&golden).expect("golden image (regenerate with PLUMBLINE_REGENERATE=1)");
        assert_eq!(
            (got.width, got.height, got.format),
            (want.width, want.height, want.format)
        );
        let diffs: Vec<f64> = got
            .data
            .iter()
            .zip(&want.data)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .collect();
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
        let max = diffs.iter().cloned().fold(0.0, f64::max);
        assert!(
            mean <= GOLDEN_MEAN_TOLERANCE && max <= GOLDEN_MAX_TOLERANCE,
            "{backend}: mean {mean}, max {max}"
        );
    }
}

#[test]
fn every_pixel_type_keeps_its_type_through_correct_and_warp() {
    let dir = TempDir::new("types");
    let cam = dir.join("camera.json");
    io::write_camera(&cam, &camera()).expect("camera");
    let calib = write_calibration(&dir, &synth::system1_r_ic());
    let h = dir.write(
        "h.json",
        r#"{"H": [[0.98, 0.05, 4], [-0.05, 0.98, 9], [0, 0, 1]]}"#,
    );
    for (format, ext) in [
        (PixelFormat::Gray8, "png"),
        (PixelFormat::Rgb8, "jpg"),
        (PixelFormat::Rgba8, "png"),
        (PixelFormat::Gray16, "tif"),
        (PixelFormat::Rgb8, "ppm"),
    ] {
        let img = StripeWall::default()
            .render(&camera(), &synth::system1_r_ic(), &reading(), format, 2)
            .expect("render");
        let input = dir.join(&format!("in_{}.{ext}", format.name()));
        write_image(&img, &input).expect("write");
        for backend in ["cpu", "auto"] {
            let output = dir.join(&format!("out_{}_{backend}.{ext}", format.name()));
            Cmd::correct(dir.path(), backend, &cam, &calib, "1,2")
                .io(&input, &output)
                .ok();
            assert_eq!(read_image(&output).expect("read").format, format);
            let warped = dir.join(&format!("warp_{}_{backend}.{ext}", format.name()));
            Cmd::warp(dir.path(), backend, &h)
                .io(&input, &warped)
                .flag("--size", "300x200")
                .ok();
            let w = read_image(&warped).expect("read");
            assert_eq!((w.width, w.height, w.format), (300, 200, format));
        }
    }
}

#[test]
fn a_batch_writes_every_frame_with_a_reading_and_names_the_one_without() {
    let dir = TempDir::new("batch");
    let cam = dir.join("camera.json");
    io::write_camera(&cam, &camera()).expect("camera");
    let calib = write_calibration(&dir, &synth::system1_r_ic());
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("mkdir");
    for (i, name) in ["a.png", "b.png", "c.png"].iter().enumerate() {
        let r = Reading::new(1.0 + i as f64, -2.0).expect("reading");
        let img = StripeWall::default()
            .render(
                &camera(),
                &synth::system1_r_ic(),
                &r,
                PixelFormat::Gray8,
                i as u64,
            )
            .expect("render");
        write_image(&img, &frames.join(name)).expect("write");
    }
    let csv = dir.write(
        "readings.csv",
        "image,theta,phi\na.png,1,-2\nc.png,3°0'0\",−2\n",
    );
    let batch = |readings: &Path, output: &Path| {
        plumbline(dir.path())
            .arg("correct")
            .flag("--backend", "cpu")
            .flag("--camera", &cam)
            .flag("--calib", &calib)
            .flag("--readings", readings)
            .io(&frames, output)
    };
    batch(&csv, Path::new("levelled")).fails(&["b.png", "no reading"]);
    let o = dir.join("levelled");
    assert!(o.join("a.png").is_file() && o.join("c.png").is_file());
    assert!(!o.join("b.png").exists());
    let h = io::read_homography(&o.join("c.homography.json")).expect("sidecar");
    assert!(h.determinant().abs() > 0.0);
    // Output folder = input folder is refused.
    batch(&csv, &frames).fails(&["overwritten"]);
    // A name that differs in case (a camera's `B.PNG` logged as `b.png`) is named as such.
    let cased = dir.write(
        "cased.csv",
        "image,theta,phi\na.png,1,-2\nB.PNG,2,-2\nc.png,3,-2\n",
    );
    batch(&cased, Path::new("cased")).fails(&["b.png", "it names B.PNG", "differs in case"]);
}

/// A PNG header claiming `w x h` pixels (no image data follows).
fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    out.extend(png_chunk(b"IHDR", &ihdr));
    out
}

#[test]
fn bad_images_and_homographies_get_one_clear_line() {
    let dir = TempDir::new("badimg");
    let (frame, cam, calib, _) = scene(&dir, PixelFormat::Rgb8);
    let correct =
        |input: &Path| Cmd::correct(dir.path(), "cpu", &cam, &calib, "1,1").io(input, "out.png");
    // A reading that turns the whole view off the same-size canvas (the demo scene's mount): no
    // black frame written.
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene");
    for tilt in ["45,45", "0,89", "0,60"] {
        Cmd::correct(
            dir.path(),
            "cpu",
            assets.join("camera.json"),
            assets.join("truth.json"),
            tilt,
        )
        .io(assets.join("view01.jpg"), "empty.png")
        .fails(&["turns the whole view off the canvas"]);
        assert!(!dir.join("empty.png").exists());
    }
    // Corrupt and truncated images.
    let corrupt = dir.write("corrupt.png", "this is not a PNG at all");
    correct(&corrupt).fails(&["corrupt.png"]);
    let bytes = std::fs::read(&frame).expect("frame");
    let truncated = dir.join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    correct(&truncated).fails(&["truncated.png", "decode"]);
    // A header claiming a huge image is refused before allocating.
    let huge = dir.join("huge.png");
    std::fs::write(&huge, png_header(200_000, 200_000)).expect("write");
    correct(&huge).fails(&["huge.png"]);
    // Unsupported pixel type (32-bit float TIFF).
    let float = dir.join("float.tif");
    image::DynamicImage::ImageRgb32F(image::ImageBuffer::new(640, 480))
        .save(&float)
        .expect("save float tiff");
    correct(&float).fails(&["float.tif", "unsupported pixel type"]);
    // Wrong frame size for the camera.
    let small = dir.join("small.png");
    write_image(&Image::new(320, 240, PixelFormat::Rgb8), &small).expect("write");
    correct(&small).fails(&["320x240", "camera"]);
    // Out-of-domain tilt, malformed tilt.
    let correct_tilt =
        |tilt: &str| Cmd::correct(dir.path(), "cpu", &cam, &calib, tilt).io(&frame, "o.png");
    correct_tilt("60,45").fails(&["domain"]);
    correct_tilt("abc").fails(&["--tilt"]);
    correct_tilt("5,5,5").fails(&["--tilt", "two angles", "got 3 value(s)"]);
    correct_tilt("5").fails(&["--tilt", "two angles", "got 1 value(s)"]);
    // Singular homography, zero size, unknown output format, missing input.
    let singular = dir.write(
        "singular.json",
        r#"{"H": [[1, 2, 3], [2, 4, 6], [0, 0, 1]]}"#,
    );
    let warp = |h: &Path, size: &str, output: &str, input: &Path| {
        Cmd::warp(dir.path(), "cpu", h)
            .io(input, output)
            .flag("--size", size)
    };
    warp(&singular, "100x100", "w.png", &frame).fails(&["singular.json", "singular"]);
    let ok_h = dir.write("ok.json", r#"{"H": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}"#);
    warp(&ok_h, "0x100", "w.png", &frame).fails(&["--size"]);
    warp(&ok_h, "100x100", "w.bmp", &frame).fails(&["w.bmp", "extension"]);
    warp(&ok_h, "100x100", "w.png", &dir.join("nope.png")).fails(&["nope.png"]);
    let bad_h = dir.write("bad.json", r#"{"H": [[1, 0], [0, 1, 0], [0, 0, 1]]}"#);
    warp(&bad_h, "100x100", "w.png", &frame).fails(&["bad.json", "H[0]"]);
    // A homography that maps the whole input off the output is refused, not written black.
    let away = dir.write(
        "away.json",
        r#"{"H": [[1, 0, -5000], [0, 1, 0], [0, 0, 1]]}"#,
    );
    warp(&away, "100x100", "w.png", &frame).fails(&["away.json", "maps no pixel", "all black"]);
    // A homography's scale, sign included, is arbitrary: -2 I and 1e300 I are the identity, and a
    // shift by many pixels is not singular.
    let identity = dir.join("identity.png");
    warp(&ok_h, "100x100", "identity.png", &frame).ok();
    for (name, h) in [
        (
            "minus.json",
            r#"{"H": [[-2, 0, 0], [0, -2, 0], [0, 0, -2]]}"#,
        ),
        (
            "huge.json",
            r#"{"H": [[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300]]}"#,
        ),
    ] {
        let h = dir.write(name, h);
        let scaled = dir.join("scaled.png");
        warp(&h, "100x100", "scaled.png", &frame).ok();
        assert_eq!(
            read_image(&scaled).expect("read").data,
            read_image(&identity).expect("read").data,
            "{name} is the identity"
        );
    }
    let shift = dir.write(
        "shift.json",
        r#"{"H": [[1, 0, -100000], [0, 1, 0], [0, 0, 1]]}"#,
    );
    warp(&shift, "100x100", "w.png", &frame).fails(&["maps no pixel"]);
    // Views inside the output that cover no pixel centre: a 0.3 px blob between centres, and the
    // frame squashed into a line between two rows (both were written black with exit 0).
    let blob = r#"{"H": [[0.001, 0, 50.4], [0, 0.001, 50.4], [0, 0, 1]]}"#;
    warp(&dir.write("blob.json", blob), "100x100", "w.png", &frame)
        .fails(&["blob.json", "maps no pixel"]);
    let line = r#"{"H": [[1, 0, 0.5], [0, 0.001, 50.4], [0, 0, 1]]}"#;
    warp(&dir.write("line.json", line), "100x100", "w.png", &frame)
        .fails(&["line.json", "maps no pixel"]);
    // ... and one that does cover a centre is written.
    let dot = dir.write(
        "dot.json",
        r#"{"H": [[0.001, 0, 50], [0, 0.001, 50], [0, 0, 1]]}"#,
    );
    warp(&dot, "100x100", "dot.png", &frame).ok();
    // Outputs are checked before any work: the frame budget bounds the output too (a 400 MP
    // output was made under --max-megapixels 1), a JPEG side over 65535 and a TIFF over 4 GiB.
    warp(&ok_h, "20000x20000", "w.png", &frame)
        .flag("--max-megapixels", "1")
        .fails(&["--size", "400 megapixels", "--max-megapixels 1"]);
    warp(&ok_h, "65536x1", "w.jpg", &frame).fails(&["w.jpg", "65535"]);
    let wide = dir.join("rgba16.png");
    write_image(&Image::new(4, 4, PixelFormat::Rgba16), &wide).expect("write");
    warp(&ok_h, "30000x20000", "w.tif", &wide)
        .flag("--max-megapixels", "700")
        .fails(&["w.tif", "4 GiB"]);
    // Nothing was written by any failure.
    for name in ["out.png", "o.png", "w.png", "w.bmp", "w.jpg", "w.tif"] {
        assert!(!dir.join(name).exists(), "{name} written despite the error");
    }
    // --backend gpu without an adapter must fail cleanly, not fall back silently.
    if !gpu_expected() {
        let out = Cmd::warp(dir.path(), "gpu", &ok_h)
            .io(&frame, "g.png")
            .run();
        if !out.status.success() {
            assert_clean_failure(&out, &["GPU"]);
        }
    }
}

#[test]
fn a_panorama_the_gpu_cannot_hold_is_refused_by_gpu_and_levelled_on_the_cpu_by_auto() {
    let Some(ctx) = crate::util::gpu() else {
        return;
    };
    let dir = TempDir::new("panorama");
    // A 20000x1000 RGB16 panorama (four 16-bit words a pixel on the device: 160 MB) turned 3°:
    // each output row reads all 1000 input rows, more than lavapipe's 128 MiB binding holds.
    let (w, h) = (20000u32, 1000u32);
    let data: Vec<u8> = (0..w as usize * h as usize * 3)
        .flat_map(|i| (((i * 2654435761) >> 7) as u16).to_le_bytes())
        .collect();
    let frame = dir.join("pano.ppm");
    write_image(
        &Image::from_raw(w, h, PixelFormat::Rgb16, data).expect("image"),
        &frame,
    )
    .expect("write");
    let (s, c) = 3f64.to_radians().sin_cos();
    let (cx, cy) = ((w - 1) as f64 / 2.0, (h - 1) as f64 / 2.0);
    let hm = dir.write(
        "turn.json",
        &format!(
            r#"{{"H": [[{c}, {}, {}], [{s}, {c}, {}], [0, 0, 1]]}}"#,
            -s,
            cx - c * cx + s * cy,
            cy - s * cx - c * cy
        ),
    );
    // Named, the adapter is auto's even where it renders in software (lavapipe in CI).
    let run = |backend: &str, out: &str| {
        Cmd::warp(dir.path(), backend, &hm)
            .io(&frame, out)
            .env(ADAPTER_NAME_VARIABLE, &ctx.info.name)
    };
    let device_holds_it = ctx.limits.max_storage_buffer_binding_size >= 8 * w as u64 * h as u64
        && ctx.limits.max_texture_dimension_2d >= w;
    let cpu = run("cpu", "cpu.ppm").ok();
    assert!(
        cpu.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&cpu.stderr)
    );
    let auto = run("auto", "auto.ppm").ok();
    let note = String::from_utf8_lossy(&auto.stderr).to_string();
    let levelled = |name: &str| read_image(&dir.join(name)).expect("read");
    if device_holds_it {
        assert!(note.is_empty(), "{note}");
        return;
    }
    assert!(
        note.contains("1 frame(s) over the GPU's limits") && note.contains("CPU backend"),
        "{note}"
    );
    assert_eq!(
        levelled("auto.ppm"),
        levelled("cpu.ppm"),
        "auto is the CPU's result"
    );
    let refused = run("gpu", "gpu.ppm").fails(&["pano.ppm", "--backend cpu", "20000x1000"]);
    assert!(!refused.contains('\n'), "one line: {refused}");
    assert!(!dir.join("gpu.ppm").exists(), "a refused frame left output");
}

#[test]
fn devices_lists_the_adapter_the_tests_run_on() {
    let dir = TempDir::new("devices");
    let out = plumbline(dir.path()).arg("devices").ok();
    let text = String::from_utf8_lossy(&out.stdout);
    if gpu_expected() {
        assert!(text.contains("max storage binding"), "{text}");
        // A name filter that matches none of the adapters listed is said (`--backend gpu` would
        // refuse), and so is a backend list without Vulkan; Mesa's XDG_RUNTIME_DIR complaint is
        // kept off stderr whether the variable is unset, empty or names no folder.
        let out = plumbline(dir.path())
            .arg("devices")
            .env("WGPU_ADAPTER_NAME", "no-such-adapter")
            .ok();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains("WGPU_ADAPTER_NAME=\"no-such-adapter\" names none of these adapters"),
            "{text}"
        );
        for runtime in ["", "/nonexistent"] {
            let out = plumbline(dir.path())
                .arg("devices")
                .env("XDG_RUNTIME_DIR", runtime)
                .ok();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(stderr.is_empty(), "XDG_RUNTIME_DIR={runtime:?}: {stderr}");
        }
    } else {
        assert!(!text.trim().is_empty());
    }
    let out = plumbline(dir.path())
        .arg("devices")
        .env("WGPU_BACKEND", "gl")
        .ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("leaves out Vulkan"), "{text}");
}

#[test]
fn auto_falls_back_to_the_cpu_once_when_no_adapter_opens_and_gpu_fails() {
    let dir = TempDir::new("fallback");
    let (frame, cam, calib, _) = scene(&dir, PixelFormat::Gray8);
    let run = |backend: &str, output: &str| {
        Cmd::correct(dir.path(), backend, &cam, &calib, "1,2")
            .io(&frame, output)
            .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
            .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
    };
    let out = run("auto", "auto.png").ok();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("using the CPU backend"), "{stderr}");
    assert!(dir.join("auto.png").is_file());
    run("gpu", "gpu.png").fails(&["no GPU adapter"]);
    assert!(!dir.join("gpu.png").exists());
}

/// `auto` passes over an adapter that renders in software (lavapipe: slower than the CPU twins at
/// every kernel, 108 against 25 ms a 12 MP warp) without a word, a choice rather than a failure,
/// unless `WGPU_ADAPTER_NAME` names it, and `devices` says so; a hardware adapter is auto's.
/// `--backend gpu` runs on either.
#[test]
fn auto_passes_over_a_software_adapter_unless_it_is_named() {
    let Some(ctx) = crate::util::gpu() else {
        return;
    };
    let dir = TempDir::new("software");
    let (frame, cam, calib, _) = scene(&dir, PixelFormat::Rgb8);
    let run = |backend: &str, output: &str| {
        Cmd::correct(dir.path(), backend, &cam, &calib, "1,2").io(&frame, output)
    };
    let bytes = |name: &str| std::fs::read(dir.join(name)).expect("read");
    let quiet = |out: &std::process::Output| {
        let text = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(text.is_empty(), "{text}");
    };
    quiet(&run("cpu", "cpu.png").ok());
    quiet(&run("gpu", "gpu.png").ok());
    quiet(&run("auto", "auto.png").ok());
    let named = run("auto", "named.png").env(ADAPTER_NAME_VARIABLE, &ctx.info.name);
    quiet(&named.ok());
    assert_eq!(bytes("named.png"), bytes("gpu.png"), "named: the adapter's");
    let listed = plumbline(dir.path()).arg("devices").ok();
    let listed = String::from_utf8_lossy(&listed.stdout).to_string();
    let said =
        listed.contains("renders in software, slower than the CPU backend: auto uses the CPU");
    if ctx.info.device_type == wgpu::DeviceType::Cpu {
        assert_eq!(bytes("auto.png"), bytes("cpu.png"), "auto: the CPU twin's");
        assert!(said, "{listed}");
    } else {
        assert_eq!(bytes("auto.png"), bytes("gpu.png"), "auto: the GPU's");
        assert!(!said, "{listed}");
    }
}

/// A level camera reading level is the identity correction, whose border maps onto the input's to
/// rounding (column 0 to -1e-13): every canvas is the input, every pixel kept, on both backends. The
/// first column came out black (its source "outside"), `--fit` gave 641x481 with black borders and
/// `--crop` 637x479.
#[test]
fn the_identity_correction_keeps_every_pixel_on_every_canvas() {
    let dir = TempDir::new("identity");
    let mut img = Image::new(640, 480, PixelFormat::Gray8);
    for (i, v) in img.data.iter_mut().enumerate() {
        *v = 1 + (i * 7919 % 251) as u8;
    }
    let input = dir.join("in.png");
    write_image(&img, &input).expect("input");
    let cam = dir.write(
        "camera.json",
        r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
            "distortion": {"model": "none"}}"#,
    );
    let calib = write_calibration(
        &dir,
        &Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0),
    );
    let mut backends = vec!["cpu"];
    if gpu_expected() {
        backends.push("gpu");
    }
    for backend in backends {
        for canvas in [None, Some("--fit"), Some("--crop")] {
            let name = format!("{backend}{}.png", canvas.unwrap_or(""));
            let out = dir.join(&name);
            Cmd::correct(dir.path(), backend, &cam, &calib, "0,0")
                .args(canvas)
                .io(&input, &out)
                .ok();
            let got = read_image(&out).expect("output");
            assert_eq!((got.width, got.height), (640, 480), "{name}");
            assert!(got.data == img.data, "{name}: pixels changed");
        }
    }
}

/// A blank 640 x 480 frame of `format` (`in.png`), a camera of that size with `lens` (its
/// intrinsics and distortion, as JSON fields) and the level mounting's calibration.
fn blank_fisheye_view(
    dir: &TempDir,
    format: PixelFormat,
    lens: &str,
) -> (PathBuf, PathBuf, PathBuf) {
    let input = dir.join("in.png");
    write_image(&Image::new(640, 480, format), &input).expect("input");
    let cam = dir.write(
        "camera.json",
        &format!(r#"{{"width": 640, "height": 480, {lens}}}"#),
    );
    let calib = write_calibration(
        dir,
        &Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0),
    );
    (input, cam, calib)
}

/// A wide lens whose undistorted frame alone is over the fit canvas's limit is named as the cause,
/// not the tilt (there is none); its crop canvas, which was refused with the fit, is found.
#[test]
fn a_fit_canvas_too_large_for_the_lens_names_the_lens() {
    let dir = TempDir::new("wide_fit");
    let (input, cam, calib) = blank_fisheye_view(
        &dir,
        PixelFormat::Gray8,
        r#""fx": 300, "fy": 300, "cx": 320, "cy": 240,
            "distortion": {"model": "equidistant", "coefficients": [0, 0, 0, 0]}"#,
    );
    let line = Cmd::correct(dir.path(), "cpu", &cam, &calib, "0,0")
        .arg("--fit")
        .io(&input, dir.join("out.png"))
        .fails(&["the lens alone", "same-size canvas"]);
    assert!(!line.contains("tilt is too strong"), "{line}");
    // The crop canvas is searched about the frame's centre instead, and has no empty pixel.
    let mut img = Image::new(640, 480, PixelFormat::Gray8);
    img.data.fill(200);
    write_image(&img, &input).expect("input");
    let out = dir.join("crop.png");
    Cmd::correct(dir.path(), "cpu", &cam, &calib, "3,2")
        .arg("--crop")
        .io(&input, &out)
        .ok();
    let got = read_image(&out).expect("crop");
    assert!(
        got.width > 640 && got.height > 480,
        "{}x{}",
        got.width,
        got.height
    );
    assert!(
        got.data.iter().all(|&v| v == 200),
        "the crop has empty pixels"
    );
}

/// `--max-megapixels` bounds what is written as well as what is read: a fit canvas larger than the
/// frame and over the budget is refused, naming the flag and the canvas, and nothing is written;
/// the same-size canvas of that frame is not (the frame itself was within the budget).
#[test]
fn a_fit_canvas_over_the_pixel_budget_is_refused() {
    let dir = TempDir::new("fit_budget");
    let (input, cam, calib) = blank_fisheye_view(
        &dir,
        PixelFormat::Rgba16,
        r#""fx": 380, "fy": 380, "cx": 319.5, "cy": 239.5,
            "distortion": {"model": "equidistant", "coefficients": [0.05, 0.01, 0, 0]}"#,
    );
    let out = dir.join("out.png");
    Cmd::correct(dir.path(), "cpu", &cam, &calib, "3.5,-2.25")
        .arg("--fit")
        .flag("--max-megapixels", "0.31")
        .io(&input, &out)
        .fails(&[
            "--max-megapixels",
            "would be",
            "over the budget of 0.31 megapixels",
        ]);
    assert!(!out.exists(), "nothing written");
    Cmd::correct(dir.path(), "cpu", &cam, &calib, "3.5,-2.25")
        .flag("--max-megapixels", "0.31")
        .io(&input, &out)
        .ok();
    let got = read_image(&out).expect("same-size canvas");
    assert_eq!((got.width, got.height), (640, 480));
}
