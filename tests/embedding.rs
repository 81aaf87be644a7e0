//! The library as an embedder calls it, with values built in memory rather than read from files
//! (public fields set by hand, a camera or mounting never checked by a reader): each is refused
//! with one line naming the value, never a panic and never a frame written into a buffer too small
//! to hold it.

use nalgebra::Matrix3;
use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::detect::{DetectOptions, Detector};
use plumbline::geometry::Reading;
use plumbline::image::{encode_image, write_image, Image, ImageView, ImageViewMut, PixelFormat};
use plumbline::warp::{warp_cpu, WarpMap};
use plumbline::{synth, BackendChoice};

use crate::util::TempDir;

fn cpu() -> CorrectorOptions {
    CorrectorOptions {
        backend: BackendChoice::Cpu,
        ..CorrectorOptions::default()
    }
}

/// The error of `r` as text, which must be one line holding every needle.
fn refused<T>(r: plumbline::Result<T>, needles: &[&str]) {
    let e = match r {
        Ok(_) => panic!("accepted; expected an error holding {needles:?}"),
        Err(e) => e.to_string(),
    };
    assert_eq!(e.lines().count(), 1, "{e}");
    for n in needles {
        assert!(e.contains(n), "{e:?} lacks {n:?}");
    }
}

#[test]
fn a_frame_whose_buffer_does_not_hold_its_samples_is_refused_not_a_panic() {
    let cam = synth::street_camera();
    let reading = Reading::new(1.0, 1.0).expect("reading");
    let mut corrector = Corrector::new(cam, synth::system1_r_ic(), cpu()).expect("corrector");
    let short = Image {
        width: cam.width,
        height: cam.height,
        format: PixelFormat::Rgb8,
        data: vec![7; 100],
    };
    refused(
        corrector.correct(&short, &reading),
        &["image buffer", "holds 100 bytes"],
    );
    let mut long = Image::new(cam.width, cam.height, PixelFormat::Gray8);
    long.data.push(0);
    refused(corrector.correct(&long, &reading), &["image buffer"]);
    let mut det = Detector::new(cam, DetectOptions::default(), BackendChoice::Cpu).expect("det");
    refused(det.detect(&short, None), &["image buffer"]);
    // A caller's output buffer too small for the levelled frame it claims to be.
    let good = Image::new(cam.width, cam.height, PixelFormat::Gray8);
    let (_, size) = corrector.homography(&reading).expect("homography");
    let mut ten = [0u8; 10];
    let out = ImageViewMut {
        width: size.0,
        height: size.1,
        format: PixelFormat::Gray8,
        data: &mut ten,
    };
    refused(
        corrector.correct_view(&good, &reading, out),
        &["image buffer", "holds 10 bytes"],
    );
    let view = ImageView {
        width: 4,
        height: 4,
        format: PixelFormat::Gray8,
        data: &[0; 3],
    };
    refused(view.check(), &["holds 3 bytes", "4x4 gray8"]);
}

#[test]
fn a_warp_map_whose_fields_were_set_past_its_checks_is_refused() {
    let src = Image::new(64, 48, PixelFormat::Gray8);
    let base = WarpMap::homography(&Matrix3::identity(), (64, 48), (64, 48)).expect("map");
    let mut huge = base;
    huge.out_size = (60_000, 60_000);
    refused(warp_cpu(&huge, &src), &["output size 60000x60000"]);
    let mut empty = base;
    empty.out_size = (0, 0);
    refused(warp_cpu(&empty, &src), &["0x0"]);
    let mut nan = base;
    nan.inverse = Matrix3::from_element(f64::NAN);
    refused(warp_cpu(&nan, &src), &["map", "non-finite"]);
}

#[test]
fn a_corrector_refuses_a_camera_or_mounting_its_readers_would_refuse() {
    let cam = synth::street_camera();
    let mut bad = cam;
    bad.fx = 0.0;
    refused(
        Corrector::new(bad, synth::system1_r_ic(), cpu()),
        &["camera", "fx"],
    );
    bad = cam;
    (bad.width, bad.height) = (0, 0);
    refused(
        Corrector::new(bad, synth::system1_r_ic(), cpu()),
        &["camera"],
    );
    // A camera no canvas can level opened and failed at every call (the fit canvas's error
    // pointing to the same-size canvas, which failed the same way).
    bad = cam;
    (bad.width, bad.height) = (65536, 65536);
    (bad.cx, bad.cy, bad.fx, bad.fy) = (32767.5, 32767.5, 60000.0, 60000.0);
    refused(
        Corrector::new(bad, synth::system1_r_ic(), cpu()),
        &["camera", "65536x65536", "over the largest frame"],
    );
    for r in [
        2.0 * Matrix3::identity(),
        Matrix3::zeros(),
        -Matrix3::identity(),
    ] {
        refused(Corrector::new(cam, r, cpu()), &["R_ic", "not a rotation"]);
    }
    let no_budget = CorrectorOptions {
        max_pixels: 0,
        ..cpu()
    };
    refused(
        Corrector::new(cam, synth::system1_r_ic(), no_budget),
        &["pixel budget must be > 0"],
    );
}

#[test]
fn an_empty_image_is_not_written() {
    let dir = TempDir::new("empty-image");
    for (w, h) in [(0, 0), (4, 0), (0, 4)] {
        for ext in ["tif", "png", "jpg", "ppm", "pam"] {
            let path = dir.join(&format!("e{w}x{h}.{ext}"));
            let img = Image::new(w, h, PixelFormat::Rgb8);
            refused(write_image(&img, &path), &["cannot hold a", "at least 1x1"]);
            assert!(!path.exists(), "{}", path.display());
            refused(encode_image(&img, &path), &["at least 1x1"]);
        }
    }
}

#[test]
fn a_frame_under_3x3_has_no_edges_on_either_engine() {
    for backend in [BackendChoice::Cpu, BackendChoice::Gpu] {
        if backend == BackendChoice::Gpu && crate::util::gpu().is_none() {
            continue;
        }
        for (w, h) in [(1, 1), (2, 2), (3, 1), (1, 5)] {
            let cam =
                plumbline::geometry::Camera::new(w, h, 10.0, 10.0, 0.5, 0.5, Default::default())
                    .expect("camera");
            let mut det = Detector::new(cam, DetectOptions::default(), backend).expect("detector");
            let found = det
                .detect(&Image::new(w, h, PixelFormat::Gray8), None)
                .unwrap_or_else(|e| panic!("{backend:?} {w}x{h}: {e}"));
            assert!(found.lines.is_empty(), "{backend:?} {w}x{h}");
        }
    }
}
