//! `plumbline detect` and `plumbline calibrate --images` on real files: the scene assets (rendered
//! street views with a known `R_ic`) and the OpenCV sample photo, plus their answers to bad input.

use std::path::{Path, PathBuf};

use plumbline::geometry::rotation::rotation_angle_between;
use plumbline::image::{write_image, Image, PixelFormat};
use plumbline::io;

use crate::util::{Cmd, TempDir};

/// `calibrate --images` on the twelve asset views must recover R_ic within this (degrees).
const MAX_ERROR_DEG: f64 = 0.1;

fn scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene")
}

fn truth() -> nalgebra::Matrix3<f64> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene().join("truth.json")).expect("truth"))
            .expect("json");
    let mut r = nalgebra::Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = v["R_ic"][i][j].as_f64().expect("number");
        }
    }
    r
}

#[test]
fn calibrate_from_the_asset_images_recovers_r_ic() {
    let dir = TempDir::new("calimg");
    let out = dir.join("cal.json");
    let obs = dir.join("obs.json");
    let run = Cmd::on_images(
        dir.path(),
        "calibrate",
        scene().join("camera.json"),
        [scene()],
        scene().join("readings.csv"),
    )
    .flag("--observations-out", &obs)
    .flag("--output", &out)
    .ok();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("view01.jpg") && stdout.contains("lines found"),
        "{stdout}"
    );
    let cal = io::read_calibration(&out).expect("calibration");
    let err = rotation_angle_between(&cal.r_ic, &truth()).to_degrees();
    assert!(err < MAX_ERROR_DEG, "error {err}°");
    // The detected observations feed `calibrate --observations` as they are.
    let views = io::read_observations(&obs).expect("observations");
    assert_eq!(views.len(), 12);
    assert!(
        views.iter().all(|v| v.lines.len() >= 10),
        "every view has lines"
    );
    assert!(
        stdout.contains("camera roll in the views (median)"),
        "{stdout}"
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!stderr.contains("upside down"), "{stderr}");
    readings_mirrored_are_named(&dir, &views);
}

/// Readings with their axes swapped, or one sign flipped, fit a mounting a half-turn from the truth
/// as well as the truth (plumb lines have no sign), and every levelled frame came out upside down
/// without a word: `calibrate` now warns, naming the likely causes.
fn readings_mirrored_are_named(dir: &TempDir, views: &[plumbline::solve::ImageObservation]) {
    type Mirror = fn(f64, f64) -> (f64, f64);
    let mirrors: [(&str, Mirror); 2] = [("swapped", |t, p| (p, t)), ("flipped", |t, p| (t, -p))];
    for (name, mirror) in mirrors {
        let mirrored: Vec<_> = views
            .iter()
            .map(|v| {
                let (t, p) = mirror(v.reading.theta_deg, v.reading.phi_deg);
                plumbline::solve::ImageObservation {
                    reading: plumbline::geometry::Reading::new(t, p).expect("reading"),
                    ..v.clone()
                }
            })
            .collect();
        let obs = dir.join(&format!("{name}.json"));
        io::write_observations(&obs, &mirrored).expect("observations");
        let out = dir.join(&format!("{name}_cal.json"));
        let run = Cmd::calibrate(dir.path(), scene().join("camera.json"), &obs)
            .flag("--output", &out)
            .ok();
        let cal = io::read_calibration(&out).expect("calibration");
        let off = rotation_angle_between(&cal.r_ic, &truth()).to_degrees();
        assert!(off > 170.0, "{name}: {off}° from the truth");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(
            stderr.contains("upside down") && stderr.contains("axes are swapped"),
            "{name}: {stderr}"
        );
    }
}

#[test]
fn detect_writes_observations_and_overlays() {
    let dir = TempDir::new("detect");
    let obs = dir.join("obs.json");
    let ov = dir.join("overlays");
    Cmd::detect(
        dir.path(),
        scene().join("camera.json"),
        [scene().join("view01.jpg"), scene().join("view02.jpg")],
    )
    .flag("--readings", scene().join("readings.csv"))
    .flag("--min-length", "80")
    .flag("--output", &obs)
    .flag("--overlay", &ov)
    .ok();
    let views = io::read_observations(&obs).expect("observations with readings");
    assert_eq!(views.len(), 2);
    for v in &views {
        assert!(v.lines.len() >= 5, "{}: {} lines", v.name, v.lines.len());
        for l in &v.lines {
            let len = ((l[2] - l[0]).powi(2) + (l[3] - l[1]).powi(2)).sqrt();
            assert!(
                len >= 80.0 - 6.0 - 1.0,
                "line shorter than --min-length: {len}"
            );
        }
    }
    for name in ["view01.png", "view02.png"] {
        let img = plumbline::image::read_image(&ov.join(name)).expect("overlay");
        assert_eq!(img.format, PixelFormat::Rgb8);
        // Some pixels are the kept-line green.
        assert!(
            img.data.chunks(3).any(|p| p == [40, 230, 60]),
            "{name} has no kept lines drawn"
        );
    }
}

#[test]
fn detect_with_a_calibration_votes_about_the_predicted_point() {
    let dir = TempDir::new("detcal");
    let cal = dir.join("cal.json");
    let truth = truth();
    let text = serde_json::json!({
        "R_ic": (0..3).map(|i| (0..3).map(|j| truth[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "covariance_rad2": [[1e-8, 0.0, 0.0], [0.0, 1e-8, 0.0], [0.0, 0.0, 1e-8]],
    });
    std::fs::write(&cal, text.to_string()).expect("write calib");
    let obs = dir.join("obs.json");
    Cmd::detect(
        dir.path(),
        scene().join("camera.json"),
        [scene().join("view03.jpg")],
    )
    .flag("--calib", &cal)
    .flag("--readings", scene().join("readings.csv"))
    .flag("--output", &obs)
    .ok();
    let views = io::read_observations(&obs).expect("observations");
    assert!(views[0].lines.len() >= 10);
}

#[test]
fn detect_finds_lines_in_the_real_building_photo() {
    let photo = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/photos/building.jpg");
    let dir = TempDir::new("building");
    let cam = dir.write(
        "camera.json",
        r#"{"width": 868, "height": 600, "fx": 868, "fy": 868, "cx": 433.5, "cy": 299.5, "distortion": {"model": "none"}}"#,
    );
    let obs = dir.join("obs.json");
    Cmd::detect(dir.path(), &cam, [&photo])
        .flag("--min-length", "30")
        .flag("--output", &obs)
        .ok();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&obs).expect("obs")).expect("json");
    let lines = v["images"][0]["lines"].as_array().expect("lines").len();
    // OpenCV's LSD finds 106 plumb-consistent near-vertical segments of 30 px or more here
    // (benches/lsd_compare.py); plumbline keeps about as many, every one of them consistent.
    assert!(lines >= 90, "{lines} plumb lines in building.jpg");
    assert!(
        v["images"][0]["theta_deg"].is_null(),
        "no readings given: angles are null"
    );
}

#[test]
fn images_without_lines_are_refused_clearly() {
    let dir = TempDir::new("nolines");
    let cam = dir.write(
        "camera.json",
        r#"{"width": 320, "height": 240, "fx": 300, "fy": 300, "cx": 160, "cy": 120, "distortion": {"model": "none"}}"#,
    );
    for (name, level) in [("gray.png", 128u8), ("black.png", 0u8)] {
        let mut img = Image::new(320, 240, PixelFormat::Gray8);
        img.data.fill(level);
        write_image(&img, &dir.join(name)).expect("write");
        let obs = dir.join("obs.json");
        Cmd::detect(dir.path(), &cam, [dir.join(name)])
            .flag("--output", &obs)
            .fails(&["no plumb lines"]);
        assert!(!obs.exists(), "a refused detect wrote its observations");
    }
    // calibrate --images on line-free images names the problem too.
    let csv = dir.write(
        "readings.csv",
        "image,theta,phi\ngray.png,1,2\nblack.png,-3,1\n",
    );
    Cmd::on_images(
        dir.path(),
        "calibrate",
        &cam,
        [dir.join("gray.png"), dir.join("black.png")],
        &csv,
    )
    .flag("--output", dir.join("cal.json"))
    .fails(&["no plumb lines"]);
    assert!(!dir.join("cal.json").exists(), "no partial output");
}

#[test]
fn a_readings_file_missing_an_image_names_it() {
    let dir = TempDir::new("missing");
    let csv = dir.write("readings.csv", "image,theta,phi\nview01.jpg,1,2\n");
    Cmd::on_images(
        dir.path(),
        "calibrate",
        scene().join("camera.json"),
        [scene().join("view01.jpg"), scene().join("view02.jpg")],
        &csv,
    )
    .flag("--output", dir.join("cal.json"))
    .fails(&["readings.csv", "view02.jpg"]);
    let detect = |csv: &Path| {
        Cmd::detect(
            dir.path(),
            scene().join("camera.json"),
            [scene().join("view02.jpg")],
        )
        .flag("--readings", csv)
        .flag("--output", dir.join("obs.json"))
    };
    detect(&csv).fails(&["view02.jpg"]);
    assert!(!dir.join("obs.json").exists());
    // A near miss, in case or without the extension, is named (as `correct` names it).
    for (row, near) in [("VIEW02.JPG", "VIEW02.JPG"), ("view02", "view02")] {
        let csv = dir.write("near.csv", &format!("image,theta,phi\n{row},1,2\n"));
        detect(&csv).fails(&[
            "no reading for image view02.jpg",
            &format!("it names {near}"),
        ]);
    }
}

#[test]
fn corrupt_missing_and_mis_sized_images_are_named() {
    let dir = TempDir::new("badimg");
    let bad = dir.write("broken.jpg", "not a jpeg at all");
    let obs = dir.join("obs.json");
    let detect = |image: &Path| {
        Cmd::detect(dir.path(), scene().join("camera.json"), [image]).flag("--output", &obs)
    };
    detect(&bad).fails(&["broken.jpg"]);
    detect(&dir.join("absent.png")).fails(&["absent.png"]);
    let mut small = Image::new(64, 48, PixelFormat::Gray8);
    small.data.fill(9);
    write_image(&small, &dir.join("small.png")).expect("write");
    detect(&dir.join("small.png")).fails(&["small.png", "64x48"]);
    assert!(!obs.exists());
    // In a folder, an entry named as an image that is none is named, not left out: a format
    // plumbline does not read, and a dangling symbolic link.
    let folder = dir.join("views");
    std::fs::create_dir(&folder).expect("folder");
    std::fs::copy(scene().join("view01.jpg"), folder.join("view01.jpg")).expect("copy");
    std::fs::write(folder.join("view02.webp"), b"RIFF....WEBP").expect("webp");
    detect(&folder).fails(&["view02.webp", "does not read"]);
    std::fs::remove_file(folder.join("view02.webp")).expect("remove");
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(dir.join("gone.png"), folder.join("view03.png")).expect("link");
        detect(&folder).fails(&["view03.png", "cannot be opened"]);
        let readings = scene().join("readings.csv");
        Cmd::on_images(
            dir.path(),
            "calibrate",
            scene().join("camera.json"),
            [&folder],
            readings,
        )
        .flag("--output", dir.join("calib.json"))
        .fails(&["view03.png", "cannot be opened"]);
    }
    assert!(!obs.exists());
}
