//! `plumbline import-camera` and `export-camera` on real files: the fixtures of `assets/opencv/`
//! (OpenCV `FileStorage` YAML and JSON, ROS `camera_info`, Kalibr camchains; radtan with 4, 5 and 8
//! coefficients and equidistant) keep their model exactly, number for number; the division fit runs
//! only when asked; what `export-camera` writes reads back through the importer to the same camera;
//! and bad files (a missing key, a wrong count, NaN, malformed YAML, a model the file contradicts)
//! fail with one line naming the file and the key, writing nothing.
//!
//! `tests/data/opencv_readback.py` checks the other half of the export: that OpenCV's own
//! `cv2.FileStorage` reads the written YAML back to the same numbers.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use plumbline::geometry::{Camera, Distortion};
use plumbline::intrinsics::opencv::export::{opencv_xml, opencv_yaml};
use plumbline::io;

use crate::util::{Cmd, TempDir};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/opencv")
        .join(name)
}

/// The camera of a fixture: how to import it, and what the file says (its numbers as written).
struct Expected {
    flag: &'static str,
    file: &'static str,
    extra: &'static [&'static str],
    size: (u32, u32),
    k: [f64; 4],
    model: &'static str,
    coefficients: &'static [f64],
}

/// `left.yml`'s calibration (also `left.json` and `left.xml`): fx, fy, cx, cy and its coefficients.
#[allow(
    clippy::excessive_precision,
    reason = "the numbers are written as the files write them, digits beyond an f64's included"
)]
const LEFT_K: [f64; 4] = [
    536.07343317891571,
    536.01634142171145,
    342.37047325936447,
    235.53687503804318,
];
#[allow(
    clippy::excessive_precision,
    reason = "the numbers are written as the files write them, digits beyond an f64's included"
)]
const LEFT_COEFFICIENTS: &[f64] = &[
    -0.26509009,
    -0.046744420000000002,
    0.00183303,
    -0.00031469000000000001,
    0.25231619999999999,
];

/// `opencv_fisheye.yml`'s (also `opencv_fisheye.xml`).
#[allow(
    clippy::excessive_precision,
    reason = "the numbers are written as the files write them, digits beyond an f64's included"
)]
const FISHEYE_K: [f64; 4] = [
    4.5231689453125000e+02,
    4.5242071533203125e+02,
    4.3013049316406250e+02,
    3.9774649047851562e+02,
];
#[allow(
    clippy::excessive_precision,
    reason = "the numbers are written as the files write them, digits beyond an f64's included"
)]
const FISHEYE_COEFFICIENTS: &[f64] = &[
    -6.9040398113429546e-03,
    4.3188303709030151e-02,
    -4.1431948542594910e-02,
    7.6442401856184006e-03,
];

/// Every fixture that imports, with the numbers its file holds.
#[allow(
    clippy::excessive_precision,
    reason = "the numbers are written as the files write them, digits beyond an f64's included"
)]
const FIXTURES: &[Expected] = &[
    Expected {
        flag: "--opencv",
        file: "left.yml",
        extra: &[],
        size: (640, 480),
        k: LEFT_K,
        model: "radtan",
        coefficients: LEFT_COEFFICIENTS,
    },
    Expected {
        flag: "--opencv",
        file: "left.json",
        extra: &[],
        size: (640, 480),
        k: LEFT_K,
        model: "radtan",
        coefficients: LEFT_COEFFICIENTS,
    },
    Expected {
        flag: "--opencv",
        file: "opencv_rational.yml",
        extra: &[],
        size: (1280, 720),
        k: [
            7.0241250000000002e+02,
            7.0195760000000001e+02,
            6.4183330000000001e+02,
            3.6227100000000002e+02,
        ],
        model: "radtan",
        coefficients: &[
            4.1503000000000001e-01,
            -2.1469999999999999e-02,
            2.1000000000000001e-04,
            -4.6999999999999999e-04,
            -2.8300000000000001e-03,
            7.5161999999999995e-01,
            9.3500000000000007e-03,
            -7.3099999999999997e-03,
        ],
    },
    Expected {
        flag: "--opencv",
        file: "opencv_fisheye.yml",
        extra: &[],
        size: (848, 800),
        k: FISHEYE_K,
        model: "equidistant",
        coefficients: FISHEYE_COEFFICIENTS,
    },
    Expected {
        flag: "--ros",
        file: "ros_plumb_bob.yaml",
        extra: &[],
        size: (640, 480),
        k: [
            536.07343317891571,
            536.01634142171145,
            342.37047325936447,
            235.53687503804318,
        ],
        model: "radtan",
        coefficients: &[
            -0.26509009,
            -0.046744420000000002,
            0.00183303,
            -0.00031469000000000001,
            0.25231619999999999,
        ],
    },
    Expected {
        flag: "--ros",
        file: "ros_rational_polynomial.yaml",
        extra: &[],
        size: (1280, 720),
        k: [702.4125, 701.9576, 641.8333, 362.2710],
        model: "radtan",
        coefficients: &[
            0.41503, -0.02147, 0.00021, -0.00047, -0.00283, 0.75162, 0.00935, -0.00731,
        ],
    },
    Expected {
        flag: "--ros",
        file: "ros_equidistant.yaml",
        extra: &[],
        size: (848, 800),
        k: [
            452.31689453125,
            452.42071533203125,
            430.1304931640625,
            397.7464904785156,
        ],
        model: "equidistant",
        coefficients: &[
            -0.006904039811342955,
            0.04318830370903015,
            -0.04143194854259491,
            0.007644240185618401,
        ],
    },
    Expected {
        flag: "--kalibr",
        file: "kalibr_radtan.yaml",
        extra: &[],
        size: (752, 480),
        k: [458.654, 457.296, 367.215, 248.375],
        model: "radtan",
        coefficients: &[-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
    },
    Expected {
        flag: "--kalibr",
        file: "kalibr_radtan.yaml",
        extra: &["--camera-name", "cam1"],
        size: (752, 480),
        k: [457.587, 456.134, 379.999, 255.238],
        model: "radtan",
        coefficients: &[-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05],
    },
    Expected {
        flag: "--kalibr",
        file: "kalibr_equidistant.yaml",
        extra: &[],
        size: (512, 512),
        k: [
            290.97847715128717,
            290.9733070521226,
            254.93170605935475,
            256.8974428996504,
        ],
        model: "equidistant",
        coefficients: &[
            0.0034823894022493434,
            0.0007150348452162257,
            -0.0020532361418706202,
            0.00020293673591811182,
        ],
    },
    Expected {
        flag: "--opencv",
        file: "left.xml",
        extra: &[],
        size: (640, 480),
        k: LEFT_K,
        model: "radtan",
        coefficients: LEFT_COEFFICIENTS,
    },
    Expected {
        flag: "--opencv",
        file: "opencv_fisheye.xml",
        extra: &[],
        size: (848, 800),
        k: FISHEYE_K,
        model: "equidistant",
        coefficients: FISHEYE_COEFFICIENTS,
    },
];

/// Imports a fixture through the tool into `out` and reads the camera file back.
fn import(dir: &TempDir, e: &Expected, out: &Path) -> (Camera, String) {
    let run = Cmd::import_camera_as(dir.path(), e.flag, fixture(e.file), out)
        .args(e.extra)
        .ok();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    (io::read_camera(out).expect("camera file"), stdout)
}

/// Asserts the camera holds exactly the fixture's numbers (bit for bit, no tolerance).
fn assert_exact(cam: &Camera, e: &Expected) {
    let what = format!("{} {:?}", e.file, e.extra);
    assert_eq!((cam.width, cam.height), e.size, "{what}");
    assert_eq!([cam.fx, cam.fy, cam.cx, cam.cy], e.k, "{what}");
    assert_eq!(cam.distortion.name(), e.model, "{what}");
    assert_eq!(cam.distortion.coefficients(), e.coefficients, "{what}");
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&cam.distortion.coefficients()),
        bits(e.coefficients),
        "{what}"
    );
}

#[test]
fn left_yml_imports_the_exact_radtan_model() {
    let dir = TempDir::new("import-left");
    let out = dir.join("cam.json");
    let (cam, stdout) = import(&dir, &FIXTURES[0], &out);
    assert_exact(&cam, &FIXTURES[0]);
    assert!(
        matches!(cam.distortion, Distortion::RadTan { count: 5, .. }),
        "{:?}",
        cam.distortion
    );
    assert!(
        stdout.contains("kept exactly") && stdout.contains("0 px") && !stdout.contains("lambda"),
        "{stdout}"
    );
    // The written camera file names the model and lists the five coefficients.
    let text = std::fs::read_to_string(&out).expect("camera text");
    assert!(
        text.contains("\"radtan\"") && !text.contains("lambda"),
        "{text}"
    );
}

#[test]
fn every_fixture_imports_its_model_exactly() {
    let dir = TempDir::new("import-all");
    for (i, e) in FIXTURES.iter().enumerate() {
        let out = dir.join(&format!("cam{i}.json"));
        let (cam, stdout) = import(&dir, e, &out);
        assert_exact(&cam, e);
        assert!(stdout.contains("0 px disagreement"), "{}: {stdout}", e.file);
    }
}

#[test]
fn the_division_fit_runs_only_when_asked() {
    let dir = TempDir::new("import-fit");
    for e in [&FIXTURES[0], &FIXTURES[9]] {
        let out = dir.join("fit.json");
        let run = Cmd::import_camera_as(dir.path(), e.flag, fixture(e.file), &out)
            .flag("--fit", "division")
            .flag("--max-disagreement", "100")
            .ok();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(stdout.contains("largest disagreement"), "{stdout}");
        let cam = io::read_camera(&out).expect("camera");
        assert_eq!(cam.distortion.name(), "division", "{}", e.file);
        assert_eq!([cam.fx, cam.fy, cam.cx, cam.cy], e.k);
    }
    // A fisheye wider than one division parameter can describe: refused, naming the file.
    let out = dir.join("wide.json");
    Cmd::import_camera_as(dir.path(), "--ros", fixture("ros_equidistant.yaml"), &out)
        .flag("--fit", "division")
        .fails(&[
            "ros_equidistant.yaml",
            "fitting the division model",
            "lambda",
        ]);
    assert!(!out.exists());
}

/// A `CameraInfo` message whose images are binned and cut (`binning_x`, `binning_y`, `roi`) is read
/// as the camera of those images, not of the full sensor (whose camera every pixel was 100+ px off
/// in): each published pixel sees the ray of the sensor point at its centre, and a region that does
/// not fit the sensor is refused by key.
#[test]
fn a_camera_info_of_binned_and_cut_images_is_their_camera() {
    let dir = TempDir::new("import-binned");
    let full_k = "536.07343317891571, 0.0, 342.37047325936447, 0.0, 536.01634142171145, 235.53687503804318, 0.0, 0.0, 1.0";
    let d = "-0.26509009, -0.046744420000000002, 0.00183303, -0.00031469000000000001, 0.25231619999999999";
    let message = |binning: u32, roi: (u32, u32, u32, u32)| {
        format!(
            "header:\n  seq: 1\n  frame_id: camera\nheight: 480\nwidth: 640\ndistortion_model: plumb_bob\n\
             D: [{d}]\nK: [{full_k}]\nR: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nbinning_x: {binning}\n\
             binning_y: {binning}\nroi: \n  x_offset: {}\n  y_offset: {}\n  height: {}\n  width: {}\n\
             do_rectify: False\n---\n",
            roi.0, roi.1, roi.3, roi.2
        )
    };
    let read = |name: &str, text: String| {
        let file = dir.write(name, &text);
        let out = dir.join(&format!("{name}.json"));
        let said = Cmd::import_camera_as(dir.path(), "--ros", &file, &out).ok();
        (
            io::read_camera(&out).expect("camera"),
            String::from_utf8_lossy(&said.stdout).into_owned(),
        )
    };
    let (full, _) = read("full.yaml", message(0, (0, 0, 0, 0)));
    assert_eq!((full.width, full.height), (640, 480));
    let (binned, said) = read("binned.yaml", message(2, (100, 40, 500, 400)));
    assert_eq!((binned.width, binned.height), (250, 200));
    assert!(
        said.contains("the 500x400 region at (100, 40) of the 640x480 calibration, binned 2x2"),
        "{said}"
    );
    // The division model's fit says which images it describes too (the note had ridden in the
    // kept model's description).
    let fitted = Cmd::import_camera_as(
        dir.path(),
        "--ros",
        dir.join("binned.yaml"),
        dir.join("binned-division.json"),
    )
    .flag("--fit", "division")
    .flag("--max-disagreement", "100")
    .ok();
    let said_fitted = String::from_utf8_lossy(&fitted.stdout);
    assert!(
        said_fitted.contains("division lambda")
            && said_fitted.contains("the 500x400 region at (100, 40) of the 640x480 calibration, binned 2x2, 250x200 pixels"),
        "{said_fitted}"
    );
    let division = io::read_camera(&dir.join("binned-division.json")).expect("division camera");
    assert_eq!(
        (division.width, division.height, division.fx),
        (250, 200, binned.fx)
    );
    // A published pixel (i, j) averages sensor pixels 2i, 2i+1 of the region: its centre is the
    // sensor point (100 + 2i + 0.5, 40 + 2j + 0.5), whose ray it must see.
    const RAY_TOLERANCE: f64 = 1e-12;
    for (i, j) in [(0.0, 0.0), (249.0, 199.0), (37.0, 151.0), (120.0, 97.5)] {
        let sensor = Vector2::new(100.0 + 2.0 * i + 0.5, 40.0 + 2.0 * j + 0.5);
        let (a, b) = (
            full.ray(&sensor).normalize(),
            binned.ray(&Vector2::new(i, j)).normalize(),
        );
        assert!(
            (a - b).norm() < RAY_TOLERANCE,
            "pixel ({i}, {j}): {a} vs {b}"
        );
    }
    // Binning alone, and a region to the sensor's edge (width and height 0 past an offset).
    let (halved, _) = read("halved.yaml", message(2, (0, 0, 0, 0)));
    assert_eq!(
        (halved.width, halved.height, halved.fx),
        (320, 240, full.fx / 2.0)
    );
    let (edge, _) = read("edge.yaml", message(1, (40, 0, 0, 0)));
    assert_eq!(
        (edge.width, edge.height, edge.cx),
        (600, 480, full.cx - 40.0)
    );
    // A camera_info file (as YAML or JSON) with the same fields: the same camera.
    let file_form = message(2, (100, 40, 500, 400))
        .replace(
            "height: 480\nwidth: 640",
            "image_height: 480\nimage_width: 640",
        )
        .replace("D: [", "distortion_coefficients: [")
        .replace("K: [", "camera_matrix: [");
    let (yaml_file, _) = read("file_form.yaml", file_form);
    assert_eq!(yaml_file, binned);
    let json = format!(
        r#"{{"image_width": 640, "image_height": 480, "distortion_model": "plumb_bob",
            "camera_matrix": [{full_k}], "distortion_coefficients": [{d}],
            "binning_x": 2, "binning_y": 2,
            "roi": {{"x_offset": 100, "y_offset": 40, "width": 500, "height": 400}}}}"#
    );
    let (json_file, _) = read("file_form.json", json);
    assert_eq!(json_file, binned);
    let bad = dir.write("wide.yaml", &message(2, (100, 40, 600, 400)));
    Cmd::import_camera_as(dir.path(), "--ros", &bad, dir.join("wide.json")).fails(&[
        "wide.yaml",
        "key `roi`",
        "x offset 100 + size 600",
        "640",
    ]);
    assert!(!dir.join("wide.json").exists());
}

/// A `sensor_msgs/CameraInfo` message as `rostopic echo` and `ros2 topic echo --once` print it
/// (`width`, `height`, flat `K` and `D`, or lowercase `k` and `d` in block lists) is read as the
/// camera_info file of the same camera; a file under other names lists the keys it holds.
#[test]
fn camera_info_messages_echoed_by_ros_are_read_and_other_names_are_listed() {
    let dir = TempDir::new("import-echo");
    let expected = FIXTURES
        .iter()
        .find(|e| e.file == "ros_plumb_bob.yaml")
        .expect("fixture");
    let (k, d) = (
        "536.07343317891571, 0.0, 342.37047325936447, 0.0, 536.01634142171145, 235.53687503804318, 0.0, 0.0, 1.0",
        "-0.26509009, -0.046744420000000002, 0.00183303, -0.00031469000000000001, 0.25231619999999999",
    );
    let block = |list: &str| -> String { list.split(", ").map(|v| format!("- {v}\n")).collect() };
    let ros1 = format!(
        "header:\n  seq: 1\n  stamp: {{secs: 0, nsecs: 0}}\n  frame_id: camera\nheight: 480\n\
         width: 640\ndistortion_model: plumb_bob\nD: [{d}]\nK: [{k}]\nR: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n\
         binning_x: 0\n---\n"
    );
    let ros2 = format!(
        "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: camera\nheight: 480\nwidth: 640\n\
         distortion_model: plumb_bob\nd:\n{}k:\n{}---\n",
        block(d),
        block(k)
    );
    for (name, text) in [("ros1.yaml", ros1), ("ros2.yaml", ros2)] {
        let file = dir.write(name, &text);
        let out = dir.join(&format!("{name}.json"));
        Cmd::import_camera_as(dir.path(), "--ros", &file, &out).ok();
        assert_exact(&io::read_camera(&out).expect("camera"), expected);
    }
    let renamed = dir.write(
        "kd.yml",
        "%YAML:1.0\nimage_width: 640\nimage_height: 480\nK: [1, 0, 2, 0, 1, 2, 0, 0, 1]\nD: [0, 0, 0, 0, 0]\n",
    );
    Cmd::import_camera(dir.path(), &renamed, dir.join("kd.json")).fails(&[
        "kd.yml",
        "missing key `camera_matrix`",
        "the file holds image_width, image_height, K, D",
    ]);
    // A 1920x1080 camera matrix under a 640x480 size: written, with a warning.
    let mismatched = dir.write(
        "mismatched.yml",
        "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: [1000, 0, 960, 0, 1000, 540, 0, 0, 1]\n\
         distortion_coefficients: [0, 0, 0, 0, 0]\n",
    );
    let said = Cmd::import_camera(dir.path(), &mismatched, dir.join("mismatched.json")).ok();
    let warning = String::from_utf8_lossy(&said.stderr);
    assert!(
        warning.contains("(960.0, 540.0) lies outside the 640x480 image"),
        "{warning}"
    );
}

#[test]
fn a_fisheye_file_without_its_model_key_is_told_by_the_model_flag() {
    let dir = TempDir::new("import-model");
    let text = std::fs::read_to_string(fixture("opencv_fisheye.yml")).expect("fixture");
    let bare = dir.write("bare.yml", &text.replace("distortion_model: fisheye\n", ""));
    // Four coefficients and no key: radtan without k3, or cv::fisheye? Refused, asking ...
    let out = dir.join("radtan.json");
    Cmd::import_camera(dir.path(), &bare, &out).fails(&[
        "bare.yml",
        "4 coefficients",
        "--model radtan or --model equidistant",
    ]);
    assert!(!out.exists());
    // ... and told by the flag, either way.
    Cmd::import_camera(dir.path(), &bare, &out)
        .flag("--model", "radtan")
        .ok();
    let cam = io::read_camera(&out).expect("camera");
    assert!(matches!(
        cam.distortion,
        Distortion::RadTan { count: 4, .. }
    ));
    let out = dir.join("fisheye.json");
    Cmd::import_camera(dir.path(), &bare, &out)
        .flag("--model", "equidistant")
        .ok();
    let cam = io::read_camera(&out).expect("camera");
    assert_exact(&cam, &FIXTURES[3]);
    // `equidistant` names it as well as `fisheye`.
    let named = dir.write(
        "named.yml",
        &text.replace(
            "distortion_model: fisheye",
            "distortion_model: \"equidistant\"",
        ),
    );
    Cmd::import_camera(dir.path(), &named, dir.join("named.json")).ok();
    // A flag that contradicts the file is refused, naming both.
    let refused = dir.join("refused.json");
    Cmd::import_camera(dir.path(), fixture("opencv_fisheye.yml"), &refused)
        .flag("--model", "radtan")
        .fails(&[
            "--model",
            "opencv_fisheye.yml",
            "distortion_model",
            "fisheye",
        ]);
    Cmd::import_camera_as(dir.path(), "--ros", fixture("ros_plumb_bob.yaml"), &refused)
        .flag("--model", "equidistant")
        .fails(&["--model", "ros_plumb_bob.yaml", "plumb_bob"]);
    assert!(!refused.exists());
}

#[test]
fn the_calibration_tutorials_fisheye_flag_and_comments_are_read_as_opencv_reads_them() {
    // OpenCV's calibration tutorial (camera_calibration.cpp) marks a cv::fisheye calibration with
    // `fisheye_model: 1`, writes no `distortion_model`, and writes its flags as a comment, which
    // its JSON output holds as a `//` line.
    let dir = TempDir::new("import-tutorial");
    let text = std::fs::read_to_string(fixture("opencv_fisheye.yml")).expect("fixture");
    let yml = dir.write(
        "tutorial.yml",
        &text.replace(
            "distortion_model: fisheye\n",
            "# flags: +fix_skew +recompute_extrinsic\nflags: 14\nfisheye_model: 1\n",
        ),
    );
    let json = dir.write(
        "tutorial.json",
        r#"{
    "image_width": 848,
    "image_height": 800
    // flags: +fix_skew +recompute_extrinsic
    ,
    "flags": 14,
    "fisheye_model": 1,
    "camera_matrix": { "type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
        "data": [ 4.5231689453125000e+02, 0.0, 4.3013049316406250e+02, 0.0,
            4.5242071533203125e+02, 3.9774649047851562e+02, 0.0, 0.0, 1.0 ] },
    "distortion_coefficients": { "type_id": "opencv-matrix", "rows": 4, "cols": 1, "dt": "d",
        "data": [ -6.9040398113429546e-03, 4.3188303709030151e-02,
            -4.1431948542594910e-02, 7.6442401856184006e-03 ] }
}"#,
    );
    for (name, file) in [("yml", &yml), ("json", &json)] {
        let out = dir.join(&format!("{name}.json"));
        let said = Cmd::import_camera(dir.path(), file, &out).ok();
        assert!(
            String::from_utf8_lossy(&said.stdout).contains("fisheye_model"),
            "{name}: the summary names the key it took the model from"
        );
        assert_exact(&io::read_camera(&out).expect("camera"), &FIXTURES[3]);
    }
    // The flag against a radtan model name is refused; `fisheye_model: 0` is radtan.
    let both = dir.write(
        "both.yml",
        &text.replace("fisheye\n", "plumb_bob\nfisheye_model: 1\n"),
    );
    Cmd::import_camera(dir.path(), &both, dir.join("both.json"))
        .fails(&["fisheye_model", "plumb_bob"]);
    let zero = dir.write(
        "zero.yml",
        &text.replace("distortion_model: fisheye\n", "fisheye_model: 0\n"),
    );
    Cmd::import_camera(dir.path(), &zero, dir.join("zero.json")).ok();
    assert!(matches!(
        io::read_camera(&dir.join("zero.json"))
            .expect("camera")
            .distortion,
        Distortion::RadTan { count: 4, .. }
    ));
    // ... and refused beside a key naming the fisheye.
    let against = dir.write(
        "against.yml",
        &text.replace("fisheye\n", "fisheye\nfisheye_model: 0\n"),
    );
    Cmd::import_camera(dir.path(), &against, dir.join("against.json")).fails(&[
        "fisheye_model",
        "is 0",
        "\"fisheye\"",
    ]);
    // ROS's model names keep their counts in an OpenCV file: plumb_bob is 4 or 5 numbers, and 8
    // of them (as drivers publish it) are its 5 where k4..k6 are 0, refused naming k4 where not.
    let eight = |name: &str, tail: &str| {
        dir.write(
            name,
            &text
                .replace("distortion_model: fisheye", "distortion_model: plumb_bob")
                .replace("rows: 4", "rows: 8")
                .replace(
                    "7.6442401856184006e-03 ]",
                    &format!("7.6442401856184006e-03, {tail} ]"),
                ),
        )
    };
    let zeros = Cmd::import_camera(
        dir.path(),
        eight("eight.yml", "0, 0, 0, 0"),
        dir.join("eight.json"),
    )
    .ok();
    let said = String::from_utf8_lossy(&zeros.stdout);
    assert!(
        said.contains("k4, k5, k6 all 0: the 5-number model plumb_bob takes"),
        "{said}"
    );
    let kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eight.json")).unwrap()).unwrap();
    assert_eq!(
        kept["distortion"]["coefficients"].as_array().map(Vec::len),
        Some(5)
    );
    Cmd::import_camera(
        dir.path(),
        eight("eight_k4.yml", "0, 0.25, 0, 0"),
        dir.join("k4.json"),
    )
    .fails(&[
        "plumb_bob",
        "got 8",
        "k4 = 0.25 is not 0",
        "rational_polynomial",
    ]);
    // cv::omnidir's `xi`: refused by name, never read as radtan.
    let omni = dir.write(
        "omni.yml",
        &text.replace("distortion_model: fisheye\n", "xi: 1.2\n"),
    );
    Cmd::import_camera(dir.path(), &omni, dir.join("omni.json")).fails(&["`xi`", "omnidir"]);
    // OpenCV's .Nan in its JSON names the key; an empty file and a gzip'd one say what they are.
    let nan = dir.write(
        "nan.json",
        &std::fs::read_to_string(&json)
            .expect("json")
            .replace("-6.9040398113429546e-03", ".Nan"),
    );
    Cmd::import_camera(dir.path(), &nan, dir.join("n.json")).fails(&[
        "distortion_coefficients.data[0]",
        ".Nan is not a finite number",
    ]);
    // A camera matrix as nested arrays must be rectangular: nine numbers in ragged rows are refused,
    // the same rows whole are read.
    let tutorial = std::fs::read_to_string(&json).expect("json");
    let cm_start = tutorial
        .find("{ \"type_id\"")
        .expect("camera_matrix object");
    let cm_end = cm_start + tutorial[cm_start..].find('}').expect("its end") + 1;
    let nested = |rows: &str| format!("{}{rows}{}", &tutorial[..cm_start], &tutorial[cm_end..]);
    let whole = dir.write(
        "nested.json",
        &nested("[[4.5231689453125000e+02, 0.0, 4.3013049316406250e+02], [0.0, 4.5242071533203125e+02, 3.9774649047851562e+02], [0.0, 0.0, 1.0]]"),
    );
    Cmd::import_camera(dir.path(), &whole, dir.join("nested-out.json")).ok();
    assert_exact(
        &io::read_camera(&dir.join("nested-out.json")).expect("camera"),
        &FIXTURES[3],
    );
    let ragged = dir.write(
        "ragged.json",
        &nested("[[4.5231689453125000e+02, 0.0, 4.3013049316406250e+02, 0.0], [4.5242071533203125e+02, 3.9774649047851562e+02], [0.0, 0.0, 1.0]]"),
    );
    Cmd::import_camera(dir.path(), &ragged, dir.join("r.json")).fails(&[
        "camera_matrix",
        "ragged matrix: item 1 holds 2 numbers but item 0 holds 4 numbers",
    ]);
    let empty = dir.write("empty.yml", "");
    Cmd::import_camera(dir.path(), &empty, dir.join("e.json")).fails(&["empty.yml", "is empty"]);
    // A Kalibr camchain read as ROS says what it looks like.
    Cmd::import_camera_as(
        dir.path(),
        "--ros",
        fixture("kalibr_radtan.yaml"),
        dir.join("k.json"),
    )
    .fails(&["distortion_model", "looks like a Kalibr camchain"]);
    let gz = dir.join("left.yml.gz");
    std::fs::write(&gz, [0x1f, 0x8b, 8, 0, 0, 0, 0, 0]).expect("gz");
    Cmd::import_camera(dir.path(), &gz, dir.join("g.json")).fails(&["left.yml.gz", "gzip"]);
}

#[test]
fn a_fisheye_wider_than_a_pinhole_view_is_refused_as_such_not_as_folding() {
    // A plain equidistant lens (all k = 0) whose corners are about 115° off the axis: one-to-one,
    // but beyond the 85° a levelled view holds.
    let dir = TempDir::new("import-wide");
    let wide = dir.write(
        "wide.yml",
        &std::fs::read_to_string(fixture("opencv_fisheye.yml"))
            .expect("fixture")
            .replace("4.5231689453125000e+02, 0.", "2.0e+02, 0.")
            .replace("4.5242071533203125e+02", "2.0e+02")
            .replace("-6.9040398113429546e-03, 4.3188303709030151e-02", "0., 0.")
            .replace("-4.1431948542594910e-02, 7.6442401856184006e-03", "0., 0."),
    );
    let e = Cmd::import_camera(dir.path(), &wide, dir.join("w.json"))
        .fails(&["off the optical axis", "beyond the 85°"]);
    assert!(!e.contains("folds"), "{e}");
    // The refusal names the file's own key, not a camera file's field.
    assert!(
        e.contains("key `distortion_coefficients`") && !e.contains("field `distortion"),
        "{e}"
    );
    // A skewed camera matrix: the limit is said in pixels (a millionth of fx).
    let skewed = dir.write(
        "skew.yml",
        &std::fs::read_to_string(fixture("opencv_fisheye.yml"))
            .expect("fixture")
            .replace("4.5231689453125000e+02, 0.", "4.5231689453125000e+02, 0.5"),
    );
    let e = Cmd::import_camera(dir.path(), &skewed, dir.join("s.json"))
        .fails(&["skew K[0][1] = 0.5", "camera_matrix"]);
    assert!(e.contains("x fx = 4.52e-4 px"), "{e}");
}

#[test]
fn export_round_trips_through_the_importer_exactly() {
    let dir = TempDir::new("export");
    for (i, e) in FIXTURES.iter().enumerate() {
        let cam_path = dir.join(&format!("cam{i}.json"));
        let (cam, _) = import(&dir, e, &cam_path);
        let yml = dir.join(&format!("cam{i}.yml"));
        let run = Cmd::export_camera(dir.path(), &cam_path, &yml).ok();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(stdout.contains("written exactly"), "{stdout}");
        let text = std::fs::read_to_string(&yml).expect("exported text");
        assert_eq!(text, opencv_yaml(&cam).expect("yaml"), "{}", e.file);
        assert!(text.starts_with("%YAML:1.0\n---\n"), "{text}");
        for needle in [
            "camera_matrix: !!opencv-matrix",
            "distortion_coefficients: !!opencv-matrix",
            "dt: d",
            &format!("image_width: {}", e.size.0),
            &format!("image_height: {}", e.size.1),
            &format!("cols: {}", e.coefficients.len()),
        ] {
            assert!(
                text.contains(needle),
                "{}: no {needle:?} in\n{text}",
                e.file
            );
        }
        let model = if e.model == "equidistant" {
            "distortion_model: fisheye\n"
        } else {
            "distortion_model: radtan\n"
        };
        assert!(text.contains(model), "{text}");
        // Back through the importer: the same camera, bit for bit.
        let back = dir.join(&format!("back{i}.json"));
        Cmd::import_camera(dir.path(), &yml, &back).ok();
        assert_eq!(io::read_camera(&back).expect("back"), cam, "{}", e.file);
        assert_exact(&io::read_camera(&back).expect("back"), e);
        // A `.xml` path gets FileStorage XML, read back the same.
        let xml = dir.join(&format!("cam{i}.XML"));
        Cmd::export_camera(dir.path(), &cam_path, &xml).ok();
        let text = std::fs::read_to_string(&xml).expect("exported xml");
        assert_eq!(text, opencv_xml(&cam).expect("xml"), "{}", e.file);
        assert!(
            text.starts_with("<?xml version=\"1.0\"?>\n<opencv_storage>\n"),
            "{text}"
        );
        assert!(
            text.contains(&format!("<cols>{}</cols>", e.coefficients.len())),
            "{text}"
        );
        let back = dir.join(&format!("back{i}_xml.json"));
        Cmd::import_camera(dir.path(), &xml, &back).ok();
        assert_eq!(
            io::read_camera(&back).expect("back"),
            cam,
            "{} as XML",
            e.file
        );
        // A `.json` path gets FileStorage JSON (it was YAML under a .json name), valid JSON with
        // OpenCV's matrix objects, read back the same.
        let js = dir.join(&format!("cam{i}.json.out.json"));
        Cmd::export_camera(dir.path(), &cam_path, &js).ok();
        let text = std::fs::read_to_string(&js).expect("exported json");
        let v: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
        assert_eq!(v["camera_matrix"]["type_id"], "opencv-matrix", "{text}");
        assert_eq!(v["image_width"], e.size.0, "{text}");
        assert_eq!(
            v["distortion_coefficients"]["cols"],
            e.coefficients.len(),
            "{text}"
        );
        let back = dir.join(&format!("back{i}_json.json"));
        Cmd::import_camera(dir.path(), &js, &back).ok();
        assert_eq!(
            io::read_camera(&back).expect("back"),
            cam,
            "{} as JSON",
            e.file
        );
        // --fit radtan is for the division model: refused, not ignored, on any other.
        Cmd::export_camera(dir.path(), &cam_path, dir.join("fitted.yml"))
            .flag("--fit", "radtan")
            .fails(&["--fit radtan", "written exactly without --fit"]);
    }
    // A compressed name is refused (FileStorage would gzip it).
    let cam_path = dir.join("cam0.json");
    Cmd::export_camera(dir.path(), &cam_path, dir.join("cam.yml.gz"))
        .fails(&["cam.yml.gz", "gzip"]);
    assert!(!dir.join("cam.yml.gz").exists());
}

/// An uncalibrated driver's camera_info (`plumb_bob` with an empty D) is a camera without
/// distortion, as ROS's image_geometry reads it.
#[test]
fn an_empty_distortion_list_is_no_distortion() {
    let dir = TempDir::new("empty_d");
    let ros = dir.write(
        "empty.yaml",
        &edited(
            "ros_plumb_bob.yaml",
            "cols: 5\n  data: [-0.26509009, -0.046744420000000002, 0.00183303, -0.00031469000000000001, 0.25231619999999999]",
            "cols: 0\n  data: []",
        ),
    );
    let out = dir.join("cam.json");
    let run = Cmd::import_camera_as(dir.path(), "--ros", &ros, &out).ok();
    assert!(String::from_utf8_lossy(&run.stdout).contains("no coefficients: no distortion"));
    assert_eq!(
        io::read_camera(&out).expect("camera").distortion,
        Distortion::None
    );
}

#[test]
fn a_division_camera_is_exported_only_with_a_fitted_radtan_model() {
    let dir = TempDir::new("export-division");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene/camera.json");
    let yml = dir.join("scene.yml");
    Cmd::export_camera(dir.path(), &scene, &yml).fails(&[
        "camera.json",
        "division",
        "--fit radtan",
    ]);
    assert!(!yml.exists());
    let run = Cmd::export_camera(dir.path(), &scene, &yml)
        .flag("--fit", "radtan")
        .ok();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("largest disagreement"), "{stdout}");
    // A strong division lens that five radtan coefficients miss by 29.5 px in the corners is
    // refused (it was written with exit 0), unless the user accepts that much.
    let strong = dir.write(
        "strong.json",
        r#"{"width": 640, "height": 480, "fx": 400, "fy": 400, "cx": 320, "cy": 240,
            "distortion": {"model": "division", "lambda": -0.6}}"#,
    );
    let strong_yml = dir.join("strong.yml");
    Cmd::export_camera(dir.path(), &strong, &strong_yml)
        .flag("--fit", "radtan")
        .fails(&["strong.json", "29.502 px", "--max-disagreement"]);
    assert!(!strong_yml.exists());
    Cmd::export_camera(dir.path(), &strong, &strong_yml)
        .flag("--fit", "radtan")
        .flag("--max-disagreement", "30")
        .ok();
    Cmd::export_camera(dir.path(), &strong, &strong_yml)
        .flag("--fit", "radtan")
        .flag("--max-disagreement", "-1")
        .fails(&["--max-disagreement", "positive"]);
    let back = dir.join("back.json");
    Cmd::import_camera(dir.path(), &yml, &back).ok();
    let cam = io::read_camera(&back).expect("back");
    let original = io::read_camera(&scene).expect("scene camera");
    assert_eq!(
        [cam.fx, cam.fy, cam.cx, cam.cy],
        [original.fx, original.fy, original.cx, original.cy]
    );
    let Distortion::RadTan {
        coefficients,
        count: 5,
    } = cam.distortion
    else {
        panic!("{:?}", cam.distortion);
    };
    assert_eq!((coefficients[2], coefficients[3]), (0.0, 0.0));
    // The fitted model is close to the division model over the image (the scene's lens is mild).
    let worst = original
        .border_points()
        .iter()
        .map(|p| {
            let u = original.undistort_pixel(p);
            let q = cam
                .distort_pixel(&u)
                .expect("inside the fitted model's domain");
            (q - p).norm()
        })
        .fold(0.0, f64::max);
    assert!(
        worst < 1.0,
        "fitted radtan misses the division model by {worst} px"
    );
}

#[test]
fn no_output_is_an_input() {
    let dir = TempDir::new("import-guard");
    let input = dir.write(
        "left.yml",
        &std::fs::read_to_string(fixture("left.yml")).expect("fixture"),
    );
    let before = std::fs::read(&input).expect("read");
    Cmd::import_camera(dir.path(), &input, &input).fails(&["left.yml"]);
    let cam = dir.join("cam.json");
    Cmd::import_camera(dir.path(), &input, &cam).ok();
    Cmd::export_camera(dir.path(), &cam, &cam).fails(&["cam.json"]);
    assert_eq!(std::fs::read(&input).expect("read"), before);
    io::read_camera(&cam).expect("still a camera file");
}

/// A fixture's text with `from` replaced by `to` (which must occur).
fn edited(name: &str, from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(fixture(name)).expect("fixture");
    assert!(text.contains(from), "{name} has no {from:?}");
    text.replacen(from, to, 1)
}

/// Calibration tools write OpenCV's 12 or 14 numbers whatever model was fitted: with the thin-prism
/// and tilt terms all 0 the file is the 8-number rational model exactly, and is read as that; one
/// term that is not 0 is named.
#[test]
fn twelve_or_fourteen_coefficients_with_the_extra_terms_zero_are_the_rational_model() {
    let dir = TempDir::new("import-14");
    let extra = "0.0012, -0.0003, 0.0007, 0.0001, 0.002, -0.001 ]";
    let cases = [
        (
            "zero14.yml",
            edited("opencv_tilted14.yml", extra, "0., 0., 0., 0., 0., 0. ]"),
        ),
        (
            "zero12.yml",
            edited("opencv_tilted14.yml", extra, "0., 0., 0., 0. ]")
                .replace("cols: 14", "cols: 12"),
        ),
    ];
    for (name, text) in cases {
        let path = dir.write(name, &text);
        let out = dir.join("cam.json");
        let run = Cmd::import_camera(dir.path(), &path, &out).ok();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(
            stdout.contains("all 0: the 8-number rational model") && stdout.contains("0 px"),
            "{stdout}"
        );
        let cam = io::read_camera(&out).expect("camera");
        let want = [
            -0.26509009,
            -0.04674442,
            0.00183303,
            -0.00031469,
            0.2523162,
            0.0,
            0.0,
            0.0,
        ];
        match cam.distortion {
            Distortion::RadTan {
                count: 8,
                coefficients,
            } => assert_eq!(coefficients, want, "{name}"),
            d => panic!("{name}: {d:?}"),
        }
    }
    let tau = dir.write(
        "tau.yml",
        &edited("opencv_tilted14.yml", extra, "0., 0., 0., 0., 0., -0.001 ]"),
    );
    Cmd::import_camera(dir.path(), &tau, dir.join("tau.json"))
        .fails(&["tau.yml", "tauY = -0.001 is not 0"]);
    assert!(!dir.join("tau.json").exists());
}

#[test]
fn bad_files_fail_with_one_line_naming_the_file_and_the_key() {
    let dir = TempDir::new("import-bad");
    let out = dir.join("cam.json");
    let five = "-0.26509009, -0.046744420000000002, 0.00183303,\n       -0.00031469000000000001, 0.25231619999999999";
    let cases: Vec<(&str, &str, String, Vec<&str>)> = vec![
        // Missing keys.
        (
            "--opencv",
            "no_dist.yml",
            edited("left.yml", "distortion_coefficients:", "distortion:"),
            vec!["`distortion_coefficients`", "missing"],
        ),
        (
            "--ros",
            "no_model.yaml",
            edited("ros_plumb_bob.yaml", "distortion_model: plumb_bob\n", ""),
            vec!["missing key `distortion_model`", "plumb_bob"],
        ),
        (
            "--ros",
            "no_data.yaml",
            edited("ros_plumb_bob.yaml", "  data: [536.07", "  date: [536.07"),
            vec!["missing key `camera_matrix.data`"],
        ),
        (
            "--kalibr",
            "no_intrinsics.yaml",
            edited(
                "kalibr_radtan.yaml",
                "  intrinsics: [458",
                "  intrinsic: [458",
            ),
            vec!["missing key `cam0.intrinsics`"],
        ),
        (
            "--kalibr",
            "no_resolution.yaml",
            edited("kalibr_equidistant.yaml", "  resolution: [512, 512]\n", ""),
            vec!["missing key `cam0.resolution`"],
        ),
        // Wrong counts.
        (
            "--opencv",
            "three.yml",
            edited("left.yml", "   cols: 5", "   cols: 3").replace(five, "-0.26, -0.04, 0.001"),
            vec!["`distortion_coefficients`", "4, 5 or 8", "got 3"],
        ),
        (
            "--opencv",
            "tilted14.yml",
            std::fs::read_to_string(fixture("opencv_tilted14.yml")).expect("fixture"),
            vec![
                "`distortion_coefficients`",
                "14",
                "tilted-sensor",
                "s1 = 0.0012 is not 0",
            ],
        ),
        (
            "--opencv",
            "prism12.yml",
            edited("opencv_tilted14.yml", "   cols: 14", "   cols: 12")
                .replace(", 0.002, -0.001 ]", " ]"),
            vec![
                "`distortion_coefficients`",
                "12",
                "thin-prism",
                "s1 = 0.0012",
            ],
        ),
        (
            "--opencv",
            "fisheye5.yml",
            edited("opencv_fisheye.yml", "   rows: 4", "   rows: 5")
                .replace("7.6442401856184006e-03 ]", "7.6442401856184006e-03, 0. ]"),
            vec![
                "`distortion_coefficients`",
                "fisheye",
                "4 coefficients",
                "got 5",
            ],
        ),
        (
            "--opencv",
            "rows_cols.yml",
            edited("left.yml", "   cols: 5", "   cols: 4"),
            vec!["`distortion_coefficients`", "1x4 matrix but 5"],
        ),
        // Lines indented under a scalar (which YAML refuses) were skipped without a word, and a
        // line indented less than its mapping's first hid the lines after it.
        (
            "--opencv",
            "stray.yml",
            edited("left.yml", "image_height: 480\n", "image_height: 480\n   stray: 5\n"),
            vec!["line 5", "\"stray: 5\" is indented under `image_height: 480`"],
        ),
        (
            "--opencv",
            "stray_dt.yml",
            edited("left.yml", "   dt: d\n", "   dt: d\n      junk line\n"),
            vec!["\"junk line\" is indented under `camera_matrix.dt: d`"],
        ),
        (
            "--opencv",
            "outdented.yml",
            edited("left.yml", "   rows: 1\n", "   rows: 1\n  cols: 9\n"),
            vec!["\"cols: 9\" is indented less than the other lines of `distortion_coefficients`"],
        ),
        (
            "--ros",
            "plumb_bob8.yaml",
            edited(
                "ros_rational_polynomial.yaml",
                "rational_polynomial",
                "plumb_bob",
            ),
            vec!["`distortion_coefficients`", "plumb_bob", "got 8"],
        ),
        (
            "--kalibr",
            "intrinsics3.yaml",
            edited(
                "kalibr_radtan.yaml",
                "[458.654, 457.296, 367.215, 248.375]",
                "[458.654, 457.296, 367.215]",
            ),
            vec!["`cam0.intrinsics`", "4 numbers", "got 3"],
        ),
        (
            "--kalibr",
            "radtan5.yaml",
            edited(
                "kalibr_radtan.yaml",
                "1.76187114e-05]",
                "1.76187114e-05, 0.01]",
            ),
            vec!["`cam0.distortion_coeffs`", "got 5"],
        ),
        // Numbers that are not finite.
        (
            "--opencv",
            "nan.yml",
            edited("left.yml", "0.00183303", ".nan"),
            vec!["`distortion_coefficients.data`", "not a finite number"],
        ),
        (
            "--ros",
            "nan_k.yaml",
            edited("ros_plumb_bob.yaml", "536.07343317891571, 0,", "nan, 0,"),
            vec!["`camera_matrix.data`", "not a finite number"],
        ),
        (
            "--kalibr",
            "inf.yaml",
            edited("kalibr_radtan.yaml", "0.07395907", ".inf"),
            vec!["`cam0.distortion_coeffs`", "not a finite number"],
        ),
        // Malformed YAML.
        (
            "--opencv",
            "unclosed.yml",
            edited("left.yml", "0.25231619999999999 ]", "0.25231619999999999"),
            vec!["`distortion_coefficients.data`", "unclosed"],
        ),
        (
            "--ros",
            "no_colon.yaml",
            edited(
                "ros_plumb_bob.yaml",
                "image_height: 480",
                "image_height 480",
            ),
            vec!["line 2", "expected `key: value`"],
        ),
        (
            "--kalibr",
            "garbage.yaml",
            edited("kalibr_radtan.yaml", "[458.654,", "[458.654 oops,"),
            vec!["`cam0.intrinsics`", "\"oops\" is not a number"],
        ),
        (
            "--kalibr",
            "twice.yaml",
            edited(
                "kalibr_radtan.yaml",
                "  rostopic: /cam0/image_raw\n",
                "  rostopic: /cam0/image_raw\n  intrinsics: [1, 2, 3, 4]\n",
            ),
            vec!["`cam0.intrinsics`", "appears twice"],
        ),
        (
            "--opencv",
            "width.yml",
            edited("left.yml", "image_width: 640", "image_width: 640.5"),
            vec!["`image_width`", "whole number"],
        ),
        // Models that are not supported, and files of another format.
        (
            "--kalibr",
            "omni.yaml",
            edited(
                "kalibr_radtan.yaml",
                "camera_model: pinhole",
                "camera_model: omni",
            ),
            vec!["`cam0.camera_model`", "omni"],
        ),
        (
            "--kalibr",
            "fov.yaml",
            edited(
                "kalibr_radtan.yaml",
                "distortion_model: radtan",
                "distortion_model: fov",
            ),
            vec!["`cam0.distortion_model`", "FOV"],
        ),
        (
            "--ros",
            "unknown.yaml",
            edited("ros_plumb_bob.yaml", "plumb_bob", "mei"),
            vec!["`distortion_model`", "\"mei\"", "plumb_bob"],
        ),
        (
            "--opencv",
            "kalibr.yaml",
            std::fs::read_to_string(fixture("kalibr_radtan.yaml")).expect("fixture"),
            vec!["missing key `image_width`", "Kalibr camchain"],
        ),
        (
            "--kalibr",
            "opencv.yml",
            std::fs::read_to_string(fixture("left.yml")).expect("fixture"),
            vec!["missing key `cam0`", "OpenCV or ROS"],
        ),
        (
            "--kalibr",
            "kalibr.json",
            std::fs::read_to_string(fixture("left.json")).expect("fixture"),
            vec!["is JSON", "YAML"],
        ),
        // A whole document in flow style (PyYAML's default_flow_style=True).
        (
            "--ros",
            "flow.yaml",
            "{image_width: 640, image_height: 480, camera_matrix: {rows: 3, cols: 3, data: [1, 0, 0, \
             0, 1, 0, 0, 0, 1]}}\n"
                .to_string(),
            vec!["flow.yaml", "flow-style YAML", "block style"],
        ),
        // FileStorage XML.
        (
            "--kalibr",
            "kalibr.xml",
            std::fs::read_to_string(fixture("left.xml")).expect("fixture"),
            vec!["is XML", "YAML"],
        ),
        (
            "--opencv",
            "cut.xml",
            edited("left.xml", "</opencv_storage>", ""),
            vec!["not well-formed XML"],
        ),
        (
            "--opencv",
            "root.xml",
            "<?xml version=\"1.0\"?>\n<storage><image_width>640</image_width></storage>\n"
                .to_string(),
            vec!["root element is <storage>", "<opencv_storage>"],
        ),
        (
            "--opencv",
            "no_k.xml",
            edited("left.xml", "<camera_matrix type", "<camera_matrx type").replacen(
                "</camera_matrix>",
                "</camera_matrx>",
                1,
            ),
            vec!["missing key `camera_matrix`"],
        ),
        (
            "--opencv",
            "twice.xml",
            edited(
                "left.xml",
                "<image_height>480</image_height>",
                "<image_height>480</image_height>\n<image_width>640</image_width>",
            ),
            vec!["line 5", "`image_width`", "given twice (again on line 7)"],
        ),
        (
            "--opencv",
            "count.xml",
            edited("left.xml", "<cols>5</cols>", "<cols>4</cols>"),
            vec!["`distortion_coefficients`", "1x4 matrix but 5 number(s)"],
        ),
        (
            "--opencv",
            "nan.xml",
            edited("left.xml", "0.00183303", ".nan"),
            vec!["`distortion_coefficients`", "not a finite number"],
        ),
        (
            "--opencv",
            "word.xml",
            edited("left.xml", "0.00183303", "0.0018x"),
            vec!["`distortion_coefficients`", "\"0.0018x\" is not a number"],
        ),
        (
            "--opencv",
            "width.xml",
            edited("left.xml", "<image_width>640<", "<image_width>640.5<"),
            vec!["`image_width`", "whole number", "640.5"],
        ),
    ];
    for (flag, name, text, needles) in &cases {
        let file = dir.write(name, text);
        let mut all = vec![*name];
        all.extend(needles);
        Cmd::import_camera_as(dir.path(), flag, &file, &out).fails(&all);
        assert!(!out.exists(), "{name}: wrote a camera file");
    }
    // A camera the camchain lacks: the ones it has are named.
    Cmd::import_camera_as(dir.path(), "--kalibr", fixture("kalibr_radtan.yaml"), &out)
        .flag("--camera-name", "cam7")
        .fails(&["kalibr_radtan.yaml", "`cam7`", "cam0, cam1"]);
    // `--camera-name` belongs to Kalibr files.
    let line = Cmd::import_camera(dir.path(), fixture("left.yml"), &out)
        .flag("--camera-name", "cam1")
        .run();
    assert_eq!(line.status.code(), Some(2));
    // Exactly one source.
    let both = Cmd::import_camera(dir.path(), fixture("left.yml"), &out)
        .flag("--ros", fixture("ros_plumb_bob.yaml"))
        .run();
    assert_eq!(both.status.code(), Some(2));
    assert!(!out.exists());
}

#[test]
fn block_sequences_and_nested_lists_read_as_flow_lists_do() {
    let dir = TempDir::new("import-yaml");
    let block = edited(
        "kalibr_radtan.yaml",
        "  intrinsics: [458.654, 457.296, 367.215, 248.375]\n",
        "  intrinsics:\n  - 458.654\n  - 457.296   # fv\n  -   367.215\n  - 248.375\n",
    )
    .replace(
        "resolution: [752, 480]",
        "resolution:\n    - [752,\n       480]",
    );
    let file = dir.write("block.yaml", &block);
    let out = dir.join("cam.json");
    Cmd::import_camera_as(dir.path(), "--kalibr", &file, &out).ok();
    assert_exact(&io::read_camera(&out).expect("camera"), &FIXTURES[7]);
    // A camera matrix as nested rows, and comments after values.
    let nested = edited(
        "left.yml",
        "   data: [ 536.07343317891571, 0., 342.37047325936447, 0.,\n       536.01634142171145, 235.53687503804318, 0., 0., 1. ]",
        "   data: [[536.07343317891571, 0., 342.37047325936447], # row 0\n          [0., 536.01634142171145, 235.53687503804318],\n          [0., 0., 1.]]",
    )
    .replace("image_width: 640", "image_width: 640 # px");
    let file = dir.write("nested.yml", &nested);
    Cmd::import_camera(dir.path(), &file, &out).ok();
    assert_exact(&io::read_camera(&out).expect("camera"), &FIXTURES[0]);
}

/// FileStorage XML as older OpenCV builds and hand edits write it: three-digit exponents, comments,
/// a distortion vector written as a plain sequence, a quoted model name.
#[test]
fn filestorage_xml_variants_read_as_the_yaml_does() {
    let dir = TempDir::new("import-xml");
    let text = "<?xml version=\"1.0\"?>\n<!-- from camera_calibration -->\n<opencv_storage>\n\
        <image_width>640</image_width>\n<image_height>480.</image_height>\n\
        <camera_matrix type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n\
        <data>\n 5.3607343317891571e+002 0. 3.4237047325936447e+002 0.\n\
        5.3601634142171145e+002 2.3553687503804318e+002 0. 0. 1.</data></camera_matrix>\n\
        <!-- k1 k2 p1 p2 k3 -->\n\
        <distortion_coefficients>-0.26509009 -0.046744420000000002 0.00183303\n\
        -0.00031469000000000001 0.25231619999999999</distortion_coefficients>\n\
        <distortion_model>\"plumb_bob\"</distortion_model>\n</opencv_storage>\n";
    let file = dir.write("old.xml", text);
    let out = dir.join("old.json");
    Cmd::import_camera(dir.path(), &file, &out).ok();
    let reference = dir.join("left.json");
    Cmd::import_camera(dir.path(), fixture("left.yml"), &reference).ok();
    assert_eq!(
        io::read_camera(&out).expect("camera"),
        io::read_camera(&reference).expect("camera")
    );
}

/// Matrices written as flow mappings (`{rows: 3, cols: 3, data: [...]}`, which PyYAML writes for
/// short mappings and cv2.FileStorage reads) and a ROS camera_info as JSON (which is YAML too) read
/// as their block-style originals do; a flow matrix whose counts disagree is named.
#[test]
fn flow_style_matrices_and_json_camera_info_read_as_block_yaml_does() {
    let dir = TempDir::new("flow");
    let block = dir.join("block.json");
    Cmd::import_camera_as(dir.path(), "--ros", fixture("ros_plumb_bob.yaml"), &block).ok();
    let want = io::read_camera(&block).expect("block");
    let k = "[536.07343317891571, 0, 342.37047325936447, 0, 536.01634142171145, 235.53687503804318, 0, 0, 1]";
    let d = "[-0.26509009, -0.046744420000000002, 0.00183303, -0.00031469000000000001, 0.25231619999999999]";
    let ros = dir.write(
        "flow_ros.yaml",
        &format!(
            "image_width: 640\nimage_height: 480\ncamera_matrix: {{rows: 3, cols: 3,\n  data: {k}}}\n\
             distortion_model: plumb_bob\ndistortion_coefficients: {{rows: 1, cols: 5, data: {d}}}\n"
        ),
    );
    let cv = dir.write(
        "flow_cv.yml",
        &format!(
            "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix \
             {{rows: 3, cols: 3, dt: d, data: {k}}}\ndistortion_coefficients: !!opencv-matrix \
             {{rows: 1, cols: 5, dt: d, data: {d}}}\n"
        ),
    );
    let json = dir.write(
        "ros.json",
        &format!(
            "{{\"image_width\": 640, \"image_height\": 480, \"camera_matrix\": {{\"rows\": 3, \"cols\": 3, \
             \"data\": {k}}}, \"distortion_model\": \"plumb_bob\", \"distortion_coefficients\": \
             {{\"rows\": 1, \"cols\": 5, \"data\": {d}}}}}"
        ),
    );
    for (flag, file) in [("--ros", &ros), ("--opencv", &cv), ("--ros", &json)] {
        let out = dir.join("out.json");
        let _ = std::fs::remove_file(&out);
        Cmd::import_camera_as(dir.path(), flag, file, &out).ok();
        assert_eq!(
            io::read_camera(&out).expect("camera"),
            want,
            "{}",
            file.display()
        );
    }
    let bad = dir.write(
        "bad.yaml",
        &std::fs::read_to_string(&ros)
            .expect("ros")
            .replace("{rows: 3, cols: 3,", "{rows: 3, cols: 2,"),
    );
    Cmd::import_camera_as(dir.path(), "--ros", &bad, dir.join("bad.json"))
        .fails(&["bad.yaml", "camera_matrix"]);
}

/// A user's text is quoted in an error only in part: a 1 MB line, a 1 MB number, a 1 MB model
/// name, and a file of 300 000 zero bytes each gave an error line as long as the text.
#[test]
fn errors_quote_a_long_text_only_in_part() {
    let dir = TempDir::new("long-text");
    let long = "x".repeat(1_000_000);
    let cases = [
        ("line.yml", format!("%YAML:1.0\n{long}\n")),
        ("width.yml", format!("%YAML:1.0\nimage_width: {}\n", "9".repeat(1_000_000))),
        (
            "model.yml",
            format!(
                "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [500., 0., 320., 0., 500., 240., 0., 0., 1.]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [0., 0., 0., 0., 0.]\ndistortion_model: {long}\n"
            ),
        ),
        ("zeros.yml", "\0".repeat(300_000)),
    ];
    for (name, text) in cases {
        let file = dir.write(name, &text);
        let line = Cmd::import_camera(dir.path(), &file, dir.join("x.json"))
            .fails(&[name, "more characters"]);
        assert!(
            line.len() < 600,
            "{name}: an error line of {} bytes",
            line.len()
        );
    }
}
