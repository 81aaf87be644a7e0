//! Time-stamped readings: the `t` column of the readings CSV, its checks (key columns, times, order),
//! the reading of a frame at any time in the span (a row, or the slerp of its neighbours' up
//! directions), refusals outside the span, and still frames matched by index and frame rate.

use std::path::Path;

use nalgebra::Vector3;
use plumbline::geometry::Reading;
use plumbline::io::{
    frame_time, parse_readings, read_readings, read_readings_file, readings_from_str,
    ReadingSource, Readings, ReadingsOptions, TimedReadings, TimedRow, TIME_TOLERANCE_S,
};
use plumbline::Error;

use crate::util::TempDir;

const FILE: &str = "r.csv";

/// The time-stamped readings of `text`, which must parse.
fn timed(text: &str) -> TimedReadings {
    match parse_readings(text, Path::new(FILE), &ReadingsOptions::default()) {
        Ok(Readings::ByTime(t)) => t,
        other => panic!("{text:?}: expected time-stamped readings, got {other:?}"),
    }
}

/// Parsing `text` must fail with a message holding every needle.
fn refused(text: &str, needles: &[&str]) {
    let e = parse_readings(text, Path::new(FILE), &ReadingsOptions::default())
        .expect_err(text)
        .to_string();
    for needle in needles {
        assert!(e.contains(needle), "{text:?}: {e:?} lacks {needle:?}");
    }
}

fn up(r: &Reading) -> Vector3<f64> {
    r.up_in_inclinometer().expect("up")
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b)).to_degrees()
}

#[test]
fn a_t_column_is_read_in_any_order_with_comments_bom_and_every_line_end() {
    for text in [
        "t,theta,phi\n0,1,2\n0.5,1°30',-0.25\n",
        "\u{feff}# log of run 3\nphi, T ,theta,extra\r\n2,0,1,x\r\n\r\n# pause\r\n-0.25,.5,1°30',y\r\n",
        "t,theta,phi\r0,1,2\r5e-1,\"1°30'0\"\"\",-0.25",
    ] {
        let r = timed(text);
        let rows = r.rows();
        assert_eq!(rows.len(), 2, "{text:?}");
        assert_eq!((rows[0].t, rows[1].t), (0.0, 0.5), "{text:?}");
        assert_eq!(rows[0].reading, Reading::new(1.0, 2.0).expect("reading"));
        assert_eq!(rows[1].reading.theta_deg, 1.5, "{text:?}");
        assert_eq!(rows[1].reading.phi_deg, -0.25, "{text:?}");
        assert!(rows[0].line < rows[1].line, "{text:?}");
        assert_eq!(r.span(), (0.0, 0.5));
        assert_eq!(r.file(), Path::new(FILE));
    }
    assert_eq!(timed("t,theta,phi\n0,1,2\n1,2,3\n").rows()[1].line, 3);
    // Raw counts, as for readings by image.
    let counts = parse_readings(
        "t,theta,phi\n0,-20184,3600\n",
        Path::new(FILE),
        &ReadingsOptions {
            degrees_per_count: Some(1.0 / 3600.0),
        },
    )
    .expect("counts");
    let Readings::ByTime(counts) = counts else {
        panic!("expected time-stamped readings");
    };
    assert!((counts.rows()[0].reading.theta_deg + 20184.0 / 3600.0).abs() < 1e-12);
    assert_eq!(counts.rows()[0].reading.phi_deg, 1.0);
}

#[test]
fn a_header_with_both_image_and_t_or_neither_is_refused_naming_it() {
    refused(
        "image,t,theta,phi\na.png,0,1,2\n",
        &[
            FILE,
            "line 1",
            "`image,t,theta,phi`",
            "both `image` and `t`",
        ],
    );
    // A spreadsheet's export with `;` or tabs is named as such (a comma header gets no hint).
    refused(
        "image;theta;phi\na.png;1,5;2\n",
        &["line 1", "neither", "separated by `;`", "comma-separated"],
    );
    refused(
        "t\ttheta\tphi\n0\t1\t2\n",
        &["line 1", "neither", "separated by tabs"],
    );
    let e = parse_readings(
        "frame;x,theta,phi\n0,1,2\n",
        Path::new(FILE),
        &ReadingsOptions::default(),
    )
    .map(|_| ())
    .expect_err("no key column")
    .to_string();
    assert!(!e.contains("separated by"), "{e}");
    refused(
        "# x\nframe,theta,phi\n0,1,2\n",
        &["line 2", "`frame,theta,phi`", "neither"],
    );
    refused("t,theta\n0,1\n", &["`phi` is missing"]);
}

#[test]
fn times_must_be_finite_numbers_and_negative_zero_is_zero() {
    for (bad, needle) in [
        ("abc", "not a number"),
        ("nan", "not a number"),
        ("NaN", "not a number"),
        ("inf", "not a number"),
        ("-infinity", "not a number"),
        ("1e999", "not a finite number"),
        ("0x10", "not a number"),
        ("1 s", "not a number"),
    ] {
        refused(
            &format!("t,theta,phi\n{bad},1,2\n"),
            &["line 2", "`t`", needle],
        );
    }
    refused("t,theta,phi\n,1,2\n", &["column `t` is empty"]);
    refused("t,theta,phi\n0,60,45\n", &["line 2", "t = 0", "domain"]);
    for zero in ["-0", "-0.0e0", "-.0"] {
        let r = timed(&format!("t,theta,phi\n{zero},1,2\n1,1,2\n"));
        let t = r.rows()[0].t;
        assert!(
            t == 0.0 && t.is_sign_positive(),
            "{zero} reads as +0, got {t}"
        );
    }
    let r = timed("t,theta,phi\n-0,1,2\n");
    assert!(r.at(-0.0).is_ok());
    // A reading taken before the first frame brackets frame 0.
    let r = timed("t,theta,phi\n-0.02,1,2\n0.02,1,4\n");
    assert_eq!(r.at(0.0).expect("frame 0").1, ReadingSource::Interpolated);
    // In memory, a time that is not finite is refused too.
    let row = |t| TimedRow {
        t,
        reading: Reading::new(1.0, 2.0).expect("reading"),
        line: 0,
    };
    let e = TimedReadings::new("<log>", vec![row(0.0), row(f64::NAN)])
        .expect_err("NaN")
        .to_string();
    assert!(
        e.contains("<log>") && e.contains("row 2") && e.contains("not finite"),
        "{e}"
    );
    assert!(TimedReadings::new("<log>", vec![]).is_err());
}

#[test]
fn repeated_and_decreasing_times_are_refused_naming_both_lines() {
    refused(
        "t,theta,phi\n0,1,2\n0.5,1,2\n0.5,1,2\n",
        &["line 4", "repeats", "line 3"],
    );
    refused("t,theta,phi\n0,1,2\n0.0000004,1,2\n", &["repeats"]);
    refused(
        "t,theta,phi\n0,1,2\n2,1,2\n1,1,2\n",
        &["line 4", "line 3", "increasing time"],
    );
    timed(&format!(
        "t,theta,phi\n0,1,2\n{},1,2\n",
        3.0 * TIME_TOLERANCE_S
    ));
}

#[test]
fn the_reading_of_an_up_vector_round_trips_to_1e_12() {
    let mut worst: f64 = 0.0;
    for i in -17..=17 {
        for j in -17..=17 {
            let (t, p) = (i as f64 * 5.0, j as f64 * 5.0);
            let Ok(r) = Reading::new(t, p) else {
                continue;
            };
            let back = Reading::from_up(&up(&r)).expect("round trip");
            worst = worst
                .max((back.theta_deg - t).abs())
                .max((back.phi_deg - p).abs());
            // The up vector is the third row of R_i (eq. 6), as the convention says.
            let third = r.rotation().expect("R_i").row(2).transpose();
            assert_eq!(third, up(&r));
        }
    }
    assert!(worst < 1e-12, "worst round trip error {worst:e} deg");
    // Any length: the direction counts.
    let r = Reading::new(7.25, -3.5).expect("reading");
    let back = Reading::from_up(&(up(&r) * 42.0)).expect("scaled");
    assert!((back.theta_deg - 7.25).abs() < 1e-12 && (back.phi_deg + 3.5).abs() < 1e-12);
}

#[test]
fn midway_between_two_readings_is_the_great_circle_midpoint_of_their_up_vectors() {
    // Large tilts about different axes: per-angle interpolation is off the great circle.
    let r = timed("t,theta,phi\n0,40,0\n2,0,40\n");
    let (a, b) = (r.rows()[0].reading, r.rows()[1].reading);
    let (mid, source) = r.at(1.0).expect("midway");
    assert_eq!(source, ReadingSource::Interpolated);
    let midpoint = (up(&a) + up(&b)).normalize();
    assert!(
        (up(&mid) - midpoint).norm() < 1e-12,
        "{mid:?} vs the great-circle midpoint {midpoint:?}"
    );
    // On the arc at the time fraction: a quarter of the way, a quarter of the angle.
    let (quarter, _) = r.at(0.5).expect("quarter");
    let whole = angle_deg(&up(&a), &up(&b));
    assert!((angle_deg(&up(&a), &up(&quarter)) - whole / 4.0).abs() < 1e-9);
    assert!((angle_deg(&up(&quarter), &up(&b)) - 3.0 * whole / 4.0).abs() < 1e-9);
    // Per angle, the midpoint would be (20°, 20°): more than a degree away.
    let per_angle = Reading::new(20.0, 20.0).expect("per-angle midpoint");
    let off = angle_deg(&up(&per_angle), &midpoint);
    assert!(off > 1.0, "per-angle interpolation is only {off}° off");
    assert!(
        (mid.theta_deg - 20.0).abs() > 1.0,
        "theta {}",
        mid.theta_deg
    );
    // For small tilts the two agree closely (and the slerp is still the midpoint).
    let small = timed("t,theta,phi\n0,2,0\n2,0,2\n");
    let (mid, _) = small.at(1.0).expect("small");
    let per_angle = Reading::new(1.0, 1.0).expect("per angle");
    let small_off = angle_deg(&up(&per_angle), &up(&mid));
    assert!(small_off < 1e-3 && small_off < off / 1000.0, "{small_off}°");
}

#[test]
fn a_frame_at_a_row_s_time_gets_that_row_s_reading_as_read() {
    let r = timed("t,theta,phi\n0,1,2\n0.04,1.5,-3\n0.08,-2,0.5\n");
    for row in r.rows() {
        for dt in [0.0, 0.5 * TIME_TOLERANCE_S, -0.9 * TIME_TOLERANCE_S] {
            let (reading, source) = r.at(row.t + dt).expect("at a row");
            assert_eq!(source, ReadingSource::Reading, "t = {}", row.t + dt);
            assert_eq!(reading, row.reading);
        }
    }
    assert_eq!(ReadingSource::Reading.as_str(), "reading");
    assert_eq!(ReadingSource::Interpolated.as_str(), "interpolated");
    let (_, source) = r.at(0.04 + 3.0 * TIME_TOLERANCE_S).expect("just after");
    assert_eq!(source, ReadingSource::Interpolated);
    // Identical neighbours interpolate to themselves.
    let same = timed("t,theta,phi\n0,3,4\n1,3,4\n");
    let (reading, _) = same.at(0.3).expect("same");
    assert!((reading.theta_deg - 3.0).abs() < 1e-12 && (reading.phi_deg - 4.0).abs() < 1e-12);
}

#[test]
fn a_frame_outside_the_time_span_is_refused_naming_it_and_the_span() {
    let r = timed("t,theta,phi\n0,1,2\n10,2,3\n");
    let e = r.at(12.5).expect_err("after").to_string();
    assert_eq!(
        e,
        "r.csv: frame at t = 12.500 s lies outside the readings' time span 0.000-10.000 s"
    );
    let e = r.at(-0.25).expect_err("before").to_string();
    assert_eq!(
        e,
        "r.csv: frame at t = -0.250 s lies outside the readings' time span 0.000-10.000 s"
    );
    // Just past the end: enough digits to tell the two apart.
    let e = r.at(10.00001).expect_err("just after").to_string();
    assert!(
        e.contains("t = 10.000010 s") && e.contains("0.000000-10.000000 s"),
        "{e}"
    );
    assert!(!r.covers(10.00001) && r.covers(10.0) && r.covers(5.0));
    let e = r.at(f64::NAN).expect_err("NaN").to_string();
    assert!(e.contains("not finite"), "{e}");
    // A logger's wall clock (Unix time) against frame times from 0: said so.
    let clock = timed("t,theta,phi\n1702909800,1,2\n1702909810,2,3\n");
    let e = clock.at(0.0).expect_err("wall clock").to_string();
    assert!(e.contains("wall clock") && e.contains("subtract"), "{e}");
    assert!(!r
        .at(12.5)
        .expect_err("after")
        .to_string()
        .contains("wall clock"));
}

#[test]
fn one_row_serves_frames_at_its_own_time_only() {
    let r = timed("t,theta,phi\n2,1,2\n");
    assert_eq!(r.span(), (2.0, 2.0));
    let (reading, source) = r.at(2.0).expect("its time");
    assert_eq!(
        (reading, source),
        (r.rows()[0].reading, ReadingSource::Reading)
    );
    let e = r.at(2.5).expect_err("later").to_string();
    assert!(e.contains("time span 2.000-2.000 s"), "{e}");
    refused(
        "t,theta,phi\n# nothing yet\n",
        &["no time-stamped readings"],
    );
}

#[test]
fn still_frames_take_index_over_fps() {
    assert_eq!(frame_time(0, 25.0).expect("frame 0"), 0.0);
    assert_eq!(frame_time(50, 25.0).expect("frame 50"), 2.0);
    assert!((frame_time(7, 29.97).expect("ntsc") - 7.0 / 29.97).abs() < 1e-15);
    for bad in [0.0, -25.0, f64::NAN, f64::INFINITY, -0.0] {
        match frame_time(3, bad) {
            Err(Error::Setting { field, message }) => {
                assert_eq!(field, "fps");
                assert!(
                    message.contains("frame rate") && message.contains("> 0"),
                    "{message}"
                );
            }
            other => panic!("fps {bad}: {other:?}"),
        }
    }
    let r = timed("t,theta,phi\n0,1,2\n0.5,1,3\n1,1,4\n");
    assert_eq!(r.at_frame(1, 2.0).expect("frame 1").0, r.rows()[1].reading);
    assert_eq!(
        r.at_frame(1, 4.0).expect("frame 1").1,
        ReadingSource::Interpolated
    );
    let e = r.at_frame(3, 2.0).expect_err("frame 3").to_string();
    assert!(e.contains("t = 1.500 s"), "{e}");
    assert!(matches!(
        r.at_frame(1, 0.0),
        Err(Error::Setting { field: "fps", .. })
    ));
}

#[test]
fn opposite_up_directions_have_no_interpolation() {
    let r = timed("t,theta,phi\n0,0,90\n1,0,-90\n");
    let e = r.at(0.5).expect_err("antipodal").to_string();
    assert!(
        e.contains("opposite") && e.contains("line 2 and line 3"),
        "{e}"
    );
}

#[test]
fn files_by_image_read_as_before_and_by_time_only_through_the_new_reader() {
    let dir = TempDir::new("timed-readings");
    let by_image = dir.write("images.csv", "image,theta,phi\n/x/a.png,1,2\nb.png,3,4\n");
    let rows = read_readings(&by_image, &ReadingsOptions::default()).expect("by image");
    assert_eq!(
        read_readings_file(&by_image, &ReadingsOptions::default()).expect("by image"),
        Readings::ByImage(rows.clone())
    );
    assert_eq!(rows[0].image, "a.png");
    let by_time = dir.write("times.csv", "t,theta,phi\n0,1,2\n1,3,4\n");
    let Readings::ByTime(r) =
        read_readings_file(&by_time, &ReadingsOptions::default()).expect("by time")
    else {
        panic!("expected time-stamped readings");
    };
    assert_eq!(r.file(), by_time.as_path());
    let e = r.at(3.0).expect_err("after").to_string();
    assert!(e.starts_with(&by_time.display().to_string()), "{e}");
    let e = read_readings(&by_time, &ReadingsOptions::default())
        .expect_err("by time where by image is needed")
        .to_string();
    assert!(e.contains("times.csv") && e.contains("column `t`"), "{e}");
    let e = readings_from_str(
        "t,theta,phi\n0,1,2\n",
        Path::new(FILE),
        &ReadingsOptions::default(),
    )
    .expect_err("by time")
    .to_string();
    assert!(e.contains("time-stamped"), "{e}");
}
