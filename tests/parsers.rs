//! Parsers: the paper's Tables 3a and 3b, raw counts, the contract's JSON files, and property tests
//! feeding arbitrary bytes and near-valid text into every parser (they must answer, never panic).

use std::path::Path;

use plumbline::geometry::inclinometer::{parse_counts, parse_scale};
use plumbline::geometry::parse_angle_deg;
use plumbline::geometry::Reading;
use plumbline::io::{
    calibration_from_str, camera_from_str, observations_from_str, read_readings, readings_from_str,
    write_observations, ReadingsOptions,
};
use plumbline::solve::ImageObservation;
use proptest::prelude::*;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn dms(d: f64, m: f64, s: f64) -> f64 {
    d + m / 60.0 + s / 3600.0
}

#[test]
fn table_3a_parses_exactly_as_printed() {
    let rows = read_readings(&data("table3a.csv"), &ReadingsOptions::default()).expect("table 3a");
    assert_eq!(rows.len(), 12);
    let expected = [
        (dms(1.0, 41.0, 21.0), -dms(0.0, 26.0, 12.0)),
        (dms(7.0, 15.0, 8.0), dms(2.0, 48.0, 38.0)),
        (-dms(5.0, 36.0, 24.0), -dms(6.0, 37.0, 34.0)),
        (dms(1.0, 14.0, 16.0), dms(4.0, 16.0, 53.0)),
        (-dms(0.0, 21.0, 50.0), -dms(6.0, 16.0, 36.0)),
        (dms(5.0, 7.0, 34.0), -dms(3.0, 24.0, 27.0)),
        (dms(0.0, 44.0, 33.0), -dms(0.0, 14.0, 51.0)),
        (-dms(2.0, 53.0, 53.0), -dms(6.0, 11.0, 21.0)),
        (-dms(6.0, 20.0, 5.0), -dms(0.0, 41.0, 4.0)),
        (-dms(6.0, 36.0, 41.0), -dms(6.0, 26.0, 12.0)),
        (dms(3.0, 42.0, 48.0), -dms(7.0, 30.0, 0.0)),
        (dms(3.0, 51.0, 33.0), dms(4.0, 59.0, 42.0)),
    ];
    for (row, (t, p)) in rows.iter().zip(expected) {
        assert!((row.reading.theta_deg - t).abs() < 1e-12, "{row:?}");
        assert!((row.reading.phi_deg - p).abs() < 1e-12, "{row:?}");
    }
    assert_eq!(rows[0].image, "I01.png");
}

#[test]
fn table_3b_parses_exactly_as_printed() {
    let rows = read_readings(&data("table3b.csv"), &ReadingsOptions::default()).expect("table 3b");
    let expected = [
        (0.01, -0.03),
        (-3.15, -1.94),
        (-1.53, -1.43),
        (1.78, -0.20),
        (2.94, -0.26),
        (4.09, -0.59),
        (5.75, -0.28),
        (7.56, -0.57),
        (-9.36, -1.85),
        (-1.53, -5.75),
        (-4.54, -6.57),
        (6.12, -6.88),
        (2.18, -5.05),
        (-0.42, 5.77),
        (3.05, 3.25),
        (-2.00, 4.07),
        (-0.04, 2.95),
        (0.75, 0.89),
    ];
    assert_eq!(rows.len(), expected.len());
    for (row, (t, p)) in rows.iter().zip(expected) {
        assert_eq!((row.reading.theta_deg, row.reading.phi_deg), (t, p));
    }
}

#[test]
fn raw_counts_with_the_system_1_scale_equal_the_printed_table() {
    let scale = parse_scale("1/3600").expect("scale");
    let counts = read_readings(
        &data("table3a_counts.csv"),
        &ReadingsOptions {
            degrees_per_count: Some(scale),
        },
    )
    .expect("counts");
    let printed = read_readings(&data("table3a.csv"), &ReadingsOptions::default()).expect("dms");
    for (c, p) in counts.iter().zip(&printed) {
        assert!((c.reading.theta_deg - p.reading.theta_deg).abs() < 1e-12);
        assert!((c.reading.phi_deg - p.reading.phi_deg).abs() < 1e-12);
    }
    assert!(parse_counts("−1572", scale).is_ok());
}

#[test]
fn camera_file_errors_name_the_key() {
    let f = Path::new("cam.json");
    let ok = r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
                "distortion": {"model": "division", "lambda": -0.1}, "comment": "ignored"}"#;
    assert!(camera_from_str(ok, f).is_ok());
    // A foreign key whose values are all zero changes no lens and is read.
    let zeros = r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
                "distortion": {"model": "none", "coefficients": [0, 0, 0, 0, 0], "lambda": 0}}"#;
    assert!(camera_from_str(zeros, f).is_ok());
    let cases = [
        (
            r#"{"width": 640, "height": 480, "fy": 500, "cx": 320, "cy": 240}"#,
            "`fx`",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": "5", "fy": 500, "cx": 320, "cy": 240}"#,
            "`fx`",
        ),
        (
            r#"{"width": -1, "height": 480, "fx": 5, "fy": 500, "cx": 320, "cy": 240}"#,
            "`width`",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 0, "fy": 500, "cx": 320, "cy": 240}"#,
            "`fx`",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 5, "fy": 5, "cx": 320, "cy": 240,
               "distortion": {"model": "fisheye"}}"#,
            "distortion.model",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
               "distortion": {"model": "division"}}"#,
            "distortion.lambda",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
               "distortion": {"model": "none", "coefficients": [-0.2, 0.05, 0, 0]}}"#,
            "distortion.coefficients",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
               "distortion": {"model": "radtan", "coefficients": [0, 0, 0, 0], "lambda": -0.1}}"#,
            "distortion.lambda",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
               "distortion": {"model": "division", "lambda": -0.1, "coefficients": "k1"}}"#,
            "distortion.coefficients",
        ),
        (r#"{"width": 640, "height": 480,"#, "invalid JSON"),
        // Python's json.dump writes a float that is not finite as NaN or Infinity (serde_json named
        // only a line and column): the key is named.
        (
            r#"{"width": 640, "height": 480, "fx": NaN, "fy": 500, "cx": 320, "cy": 240}"#,
            "key `fx`: NaN is not a finite number",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
               "distortion": {"model": "division", "lambda": -Infinity}}"#,
            "key `distortion.lambda`: -Infinity is not a finite number",
        ),
        (
            r#"{"width": 640, "height": 480, "fx": 1e999}"#,
            "invalid JSON",
        ),
    ];
    for (text, needle) in cases {
        let e = camera_from_str(text, f).expect_err(text).to_string();
        assert!(e.contains("cam.json") && e.contains(needle), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }
}

#[test]
fn observation_file_errors_name_the_key() {
    let f = Path::new("obs.json");
    let cases = [
        (r#"{"img": []}"#, "`images`"),
        (
            r#"{"images": [{"name": "a", "phi_deg": 0, "lines": []}]}"#,
            "images[0].theta_deg",
        ),
        (
            r#"{"images": [{"name": "a", "theta_deg": "NaN", "phi_deg": 0, "lines": []}]}"#,
            "images[0].theta_deg",
        ),
        (
            r#"{"images": [{"name": "a", "theta_deg": NaN, "phi_deg": 0, "lines": []}]}"#,
            "images[0].theta_deg",
        ),
        (
            r#"{"images": [{"name": "a", "theta_deg": 1, "phi_deg": 0, "lines": [[1, 2, 3]]}]}"#,
            "images[0].lines[0]",
        ),
        (
            r#"{"images": [{"name": "NaN", "theta_deg": 1, "phi_deg": 0,
                            "lines": [[1, 2, Infinity, 4]]}]}"#,
            "images[0].lines[0][2]`: Infinity is not a finite number",
        ),
        (
            r#"{"images": [{"name": "a", "theta_deg": 60, "phi_deg": 50, "lines": []}]}"#,
            "domain",
        ),
        // A quarter turn and more is no pendulum reading, though its sines are a level one's.
        (
            r#"{"images": [{"name": "a", "theta_deg": 360, "phi_deg": 0, "lines": []}]}"#,
            "domain",
        ),
        // One view twice (here with two readings) would count its lines twice.
        (
            r#"{"images": [{"name": "a", "theta_deg": 1, "phi_deg": 0, "lines": []},
                           {"name": "a", "theta_deg": 5, "phi_deg": 0, "lines": []}]}"#,
            "images[1].name",
        ),
        // What `detect` writes without --readings: the view named, and how to give its reading.
        (
            r#"{"images": [{"name": "view01.jpg", "theta_deg": null, "phi_deg": null, "lines": []}]}"#,
            "images[0].theta_deg`: view \"view01.jpg\" has no reading (null, as `detect` writes it without --readings)",
        ),
    ];
    for (text, needle) in cases {
        let e = observations_from_str(text, f).expect_err(text).to_string();
        assert!(e.contains("obs.json") && e.contains(needle), "{e}");
    }
    let ok = r#"{"images": [{"name": "a", "theta_deg": "−5°36'24\"", "phi_deg": 0.5,
                 "lines": [[1, 2, 3, 400]]}]}"#;
    let views = observations_from_str(ok, f).expect("DMS strings accepted");
    assert!((views[0].reading.theta_deg + dms(5.0, 36.0, 24.0)).abs() < 1e-12);
}

/// The writer refuses what the reader would refuse (a view named twice, a blank name) and writes
/// nothing then: `write_observations` never leaves a file that `calibrate --observations` rejects.
#[test]
fn observations_writer_refuses_what_its_reader_refuses() {
    let dir = crate::util::TempDir::new("obs-writer");
    let out = dir.join("obs.json");
    let view = |name: &str| ImageObservation {
        name: name.to_string(),
        reading: Reading::new(1.0, -0.5).expect("reading"),
        lines: vec![[1.0, 2.0, 3.0, 400.0]],
    };
    for (views, needle) in [
        (
            vec![view("v.jpg"), view("w.jpg"), view("v.jpg")],
            "images[2]: \"v.jpg\" is also images[0]'s name",
        ),
        (
            vec![view("v.jpg"), view("  ")],
            "images[1]: the view's name is empty",
        ),
    ] {
        let e = write_observations(&out, &views)
            .expect_err(needle)
            .to_string();
        assert!(e.contains("obs.json") && e.contains(needle), "{e}");
        assert!(
            !out.exists(),
            "nothing is written for a refused set of views"
        );
    }
    let views = vec![view("v.jpg"), view("w.jpg")];
    write_observations(&out, &views).expect("distinct names are written");
    let back =
        plumbline::io::read_observations(&out).expect("what the writer writes, the reader reads");
    assert_eq!(back.len(), 2);
    assert_eq!(back[1].name, "w.jpg");
    assert_eq!(back[1].lines, views[1].lines);
}

#[test]
fn calibration_file_must_hold_a_rotation() {
    let f = Path::new("cal.json");
    let e = calibration_from_str(
        r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,2]], "covariance_rad2": [[0,0,0],[0,0,0],[0,0,0]]}"#,
        f,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("R_ic") && e.contains("rotation"), "{e}");
    // R_ic alone is a calibration (issue 10: the covariance is optional on reading); a covariance
    // that is there must still be one.
    let c = calibration_from_str(r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]]}"#, f).expect("R_ic only");
    assert!(c.covariance_rad2.is_none());
    let e = calibration_from_str(
        r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]], "covariance_rad2": [[0,1,0],[0,0,0],[0,0,0]]}"#,
        f,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("covariance_rad2"), "{e}");
}

fn any_text() -> impl Strategy<Value = String> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..300)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
        "[-−+0-9°'\"′″.,eE :\\[\\]{}a-z\n]{0,80}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn angle_parser_never_panics(text in any_text()) {
        if let Ok(v) = parse_angle_deg(&text) {
            prop_assert!(v.is_finite());
        }
        let _ = parse_counts(&text, 1.0 / 3600.0);
        let _ = parse_scale(&text);
    }

    #[test]
    fn json_parsers_never_panic(text in any_text()) {
        let f = Path::new("fuzz.json");
        let _ = camera_from_str(&text, f);
        let _ = observations_from_str(&text, f);
        let _ = calibration_from_str(&text, f);
    }

    #[test]
    fn csv_parser_never_panics(body in any_text()) {
        let f = Path::new("fuzz.csv");
        let _ = readings_from_str(&body, f, &ReadingsOptions::default());
        let with_header = format!("image,theta,phi\n{body}");
        let _ = readings_from_str(&with_header, f, &ReadingsOptions { degrees_per_count: Some(0.01) });
    }

    #[test]
    fn mutated_valid_observations_never_panic(pos in 0usize..200, byte in any::<u8>()) {
        let mut text = r#"{"images": [{"name": "a", "theta_deg": "1°2'3\"", "phi_deg": -0.5, "lines": [[1.5, 2, 3, 400], [5, 6, 7, 800]]}]}"#.as_bytes().to_vec();
        let p = pos % text.len();
        text[p] = byte;
        let _ = observations_from_str(&String::from_utf8_lossy(&text), Path::new("m.json"));
    }

    #[test]
    fn dms_round_trips(d in 0u32..89, m in 0u32..60, s in 0u32..60, neg in any::<bool>()) {
        let text = format!("{}{d}°{m}'{s}\"", if neg { "−" } else { "" });
        let v = parse_angle_deg(&text).expect("valid DMS");
        let expect = (d as f64 + m as f64 / 60.0 + s as f64 / 3600.0) * if neg { -1.0 } else { 1.0 };
        prop_assert!((v - expect).abs() < 1e-12);
    }
}

// Issue 11: the parsers' defects, one test each.

const GOOD_CAM: &str = r#"{"width": 1024, "height": 768, "fx": 1100, "fy": 1100, "cx": 515.3, "cy": 381.7,
    "distortion": {"model": "division", "lambda": -0.12}}"#;

/// `GOOD_CAM` with one key's value replaced.
fn cam_with(key: &str, value: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(GOOD_CAM).expect("good camera");
    let mut o = v.as_object().expect("object").clone();
    o.insert(
        key.to_string(),
        serde_json::from_str(value).expect("json value"),
    );
    serde_json::Value::Object(o).to_string()
}

#[test]
fn a_leading_utf8_bom_is_accepted_in_every_json_and_csv_reader() {
    use plumbline::intrinsics::opencv::opencv_from_str;
    use plumbline::io::homography_from_str;
    let bom = |t: &str| format!("\u{feff}{t}");
    let f = Path::new("bom.json");
    camera_from_str(&bom(GOOD_CAM), f).expect("camera with a BOM");
    observations_from_str(
        &bom(r#"{"images": [{"name": "a", "theta_deg": 1, "phi_deg": 0, "lines": []}]}"#),
        f,
    )
    .expect("observations with a BOM");
    calibration_from_str(&bom(r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]]}"#), f)
        .expect("calibration with a BOM");
    homography_from_str(&bom(r#"{"H": [[1,0,0],[0,1,0],[0,0,1]]}"#), f)
        .expect("homography with a BOM");
    let rows = readings_from_str(
        &bom("image,theta,phi\na.png,1,2\n"),
        Path::new("bom.csv"),
        &ReadingsOptions::default(),
    )
    .expect("readings with a BOM");
    assert_eq!(rows.len(), 1);
    let yaml = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\n";
    opencv_from_str(&bom(yaml), Path::new("bom.yml")).expect("OpenCV YAML with a BOM");
    let json = r#"{"image_width": 640, "image_height": 480, "camera_matrix": {"type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d", "data": [500, 0, 320, 0, 500, 240, 0, 0, 1]}, "distortion_coefficients": [-0.1, 0.01, 0, 0, 0]}"#;
    opencv_from_str(&bom(json), Path::new("bom.json")).expect("OpenCV JSON with a BOM");
}

#[test]
fn cr_only_line_ends_in_a_readings_csv_are_line_ends() {
    let f = Path::new("cr.csv");
    for text in [
        "image,theta,phi\ra.png,1,2\rb.png,0.5,-0.25\r",
        "image,theta,phi\r\na.png,1,2\r\nb.png,0.5,-0.25",
        "image,theta,phi\na.png,1,2\r\nb.png,0.5,-0.25\r",
    ] {
        let rows = readings_from_str(text, f, &ReadingsOptions::default()).expect(text);
        assert_eq!(rows.len(), 2, "{text:?}");
        assert_eq!((rows[0].line, rows[1].line), (2, 3), "{text:?}");
        assert_eq!(rows[1].reading.phi_deg, -0.25);
    }
    let e = readings_from_str(
        "image,theta,phi\ra.png,1,2\rb.png,x,2\r",
        f,
        &ReadingsOptions::default(),
    )
    .expect_err("bad theta")
    .to_string();
    assert!(e.contains("line 3") && e.contains("theta"), "{e}");
}

#[test]
fn a_whole_number_written_as_a_float_is_a_pixel_count() {
    let f = Path::new("cam.json");
    let cam = camera_from_str(&cam_with("width", "1024.0"), f).expect("1024.0 is 1024");
    assert_eq!(cam.width, 1024);
    let cam = camera_from_str(&cam_with("height", "7.68e2"), f).expect("7.68e2 is 768");
    assert_eq!(cam.height, 768);
    for bad in [
        "1024.5",
        "-1.0",
        "-1024",
        "1e300",
        "4294967296.0",
        "\"1024\"",
    ] {
        let e = camera_from_str(&cam_with("width", bad), f)
            .expect_err(bad)
            .to_string();
        assert!(
            e.contains("cam.json") && e.contains("`width`"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn implausible_focal_lengths_and_principal_points_name_the_camera_file_and_key() {
    use plumbline::geometry::camera::{
        MAX_FOCAL_RATIO, MAX_PRINCIPAL_POINT_OFFSET, MIN_FOCAL_RATIO,
    };
    let f = Path::new("cam.json");
    for (key, value) in [
        ("fx", "1e300"),
        ("fy", "1e300"),
        ("fx", "1"),
        ("fy", "0.001"),
        ("cx", "1e7"),
        ("cy", "-1e7"),
        ("cx", "-2000"),
        ("cy", "2400"),
    ] {
        let e = camera_from_str(&cam_with(key, value), f)
            .expect_err(value)
            .to_string();
        assert!(
            e.contains("cam.json") && e.contains(&format!("`{key}`")),
            "{key} {value}: {e}"
        );
        assert!(!e.contains('\n'), "{e}");
    }
    // The bounds themselves are accepted (the larger side is 1024, the width 1024, the height 768).
    let lo = MIN_FOCAL_RATIO * 1024.0;
    let hi = MAX_FOCAL_RATIO * 1024.0;
    for (key, value) in [
        ("fx", lo * 1.001),
        ("fy", hi * 0.999),
        ("cx", -MAX_PRINCIPAL_POINT_OFFSET * 1024.0 + 1.0),
        ("cy", (1.0 + MAX_PRINCIPAL_POINT_OFFSET) * 768.0 - 1.0),
    ] {
        let mut text = cam_with(key, &value.to_string());
        // Both focal lengths at the bound (one alone would differ from the other over 10-fold).
        if let Some(other) = [("fx", "fy"), ("fy", "fx")].iter().find(|p| p.0 == key) {
            let v: serde_json::Value = serde_json::from_str(&text).expect("json");
            let mut o = v.as_object().expect("object").clone();
            o.insert(other.1.to_string(), serde_json::json!(value));
            text = serde_json::Value::Object(o).to_string();
        }
        // A very short or very off-centre focal length needs no distortion to stay invertible.
        text = text.replace(r#""lambda":-0.12"#, r#""lambda":0.0"#);
        camera_from_str(&text, f).unwrap_or_else(|e| panic!("{key} {value}: {e}"));
    }
}

/// Focal lengths that differ more than `MAX_FOCAL_ASPECT`-fold are a typing slip, not a lens
/// (`"fy": 50000` for 500 passed); an anamorphic 2x squeeze is a lens.
#[test]
fn focal_lengths_differing_over_tenfold_are_refused() {
    use plumbline::geometry::camera::MAX_FOCAL_ASPECT;
    let f = Path::new("cam.json");
    let e = camera_from_str(
        &cam_with("fy", &(1100.0 * MAX_FOCAL_ASPECT * 1.01).to_string()),
        f,
    )
    .expect_err("11-fold")
    .to_string();
    assert!(e.contains("cam.json") && e.contains("mistyped"), "{e}");
    camera_from_str(&cam_with("fy", "2200"), f).expect("a 2x anamorphic squeeze");
}

#[test]
fn duplicated_keys_are_refused_in_every_json_file() {
    use plumbline::io::homography_from_str;
    let f = Path::new("dup.json");
    let text = GOOD_CAM.replacen("\"fx\": 1100,", "\"fx\": 1100, \"fx\": 900,", 1);
    let e = camera_from_str(&text, f).expect_err("two fx").to_string();
    assert!(e.contains("dup.json") && e.contains("`fx`"), "{e}");
    let e = observations_from_str(
        r#"{"images": [{"name": "a", "theta_deg": 1, "theta_deg": 2, "phi_deg": 0, "lines": []}]}"#,
        f,
    )
    .expect_err("two theta_deg")
    .to_string();
    assert!(
        e.contains("dup.json") && e.contains("`images[0].theta_deg`"),
        "{e}"
    );
    let e = calibration_from_str(
        r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]], "R_ic": [[1,0,0],[0,0,1],[0,-1,0]]}"#,
        f,
    )
    .expect_err("two R_ic")
    .to_string();
    assert!(e.contains("`R_ic`"), "{e}");
    let e = homography_from_str(r#"{"H": [[1,0,0],[0,1,0],[0,0,1]], "H": 1}"#, f)
        .expect_err("two H")
        .to_string();
    assert!(e.contains("`H`"), "{e}");
}

#[test]
fn every_error_renders_on_one_line_and_names_an_os_error_once() {
    use plumbline::Error;
    let cases = [
        Error::parse("a\nb.json", "first\nsecond\r\nthird"),
        Error::invalid("ctx\r", "x\ny"),
        Error::setting("size", "one\ntwo"),
        Error::Degenerate("a\nb".into()),
        Error::Gpu("Validation Error\n\nCaused by:\n    In Device::create_buffer\n".into()),
        Error::io("dir\n/x.json", std::io::Error::other("line one\nline two")),
    ];
    for e in cases {
        let text = format!("{:#}", anyhow::Error::from(e));
        assert!(!text.contains('\n') && !text.contains('\r'), "{text:?}");
    }
    let missing = Path::new("/no/such/dir/camera.json");
    let e = plumbline::io::read_camera(missing).expect_err("missing file");
    let text = format!("{:#}", anyhow::Error::from(e));
    assert_eq!(text.matches("(os error").count(), 1, "{text}");
    assert!(text.contains("camera.json"), "{text}");
    let e = plumbline::io::read_camera(missing).expect_err("missing file");
    assert_eq!(
        e.io_error().map(|io| io.kind()),
        Some(std::io::ErrorKind::NotFound),
        "the OS error stays reachable"
    );
}
