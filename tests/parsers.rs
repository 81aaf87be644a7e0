//! Parsers: the paper's Tables 3a and 3b, raw counts, the contract's JSON files, and property tests
//! feeding arbitrary bytes and near-valid text into every parser (they must answer, never panic).

use std::path::Path;

use plumbline::geometry::inclinometer::{parse_counts, parse_scale};
use plumbline::geometry::parse_angle_deg;
use plumbline::io::{
    calibration_from_str, camera_from_str, observations_from_str, read_readings, readings_from_str,
    ReadingsOptions,
};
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
        (r#"{"width": 640, "height": 480,"#, "invalid JSON"),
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
            r#"{"images": [{"name": "a", "theta_deg": 1, "phi_deg": 0, "lines": [[1, 2, 3]]}]}"#,
            "images[0].lines[0]",
        ),
        (
            r#"{"images": [{"name": "a", "theta_deg": 60, "phi_deg": 50, "lines": []}]}"#,
            "domain",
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
