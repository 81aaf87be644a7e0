//! The `plumbline` binary on real files: `demo`, `calibrate`, and its answers to bad input.

use plumbline::geometry::rotation::rotation_angle_between;
use plumbline::io;
use plumbline::synth::{self, SceneOptions};

use crate::util::{plumbline, Cmd, TempDir};

/// The demo must recover R_ic to better than this (degrees).
const DEMO_TOLERANCE_DEG: f64 = 0.1;

/// Writes a System 1 camera and observations into `dir`; returns their paths.
fn system1_files(dir: &TempDir, seed: u64) -> (std::path::PathBuf, std::path::PathBuf) {
    let cam = synth::system1_camera(true);
    let (views, _) = synth::synthetic_observations(
        &cam,
        &synth::system1_r_ic(),
        &synth::system1_readings(),
        &SceneOptions::default(),
        seed,
    )
    .expect("scene");
    let c = dir.join("camera.json");
    let o = dir.join("observations.json");
    io::write_camera(&c, &cam).expect("camera");
    io::write_observations(&o, &views).expect("observations");
    (c, o)
}

#[test]
fn demo_runs_with_no_arguments_and_reports_its_error() {
    let dir = TempDir::new("demo");
    let out = plumbline(dir.path()).arg("demo").ok();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let err: f64 = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("ERROR: "))
        .and_then(|l| l.split('°').next())
        .and_then(|v| v.parse().ok())
        .expect("demo prints its error");
    assert!(err < DEMO_TOLERANCE_DEG, "demo error {err}°");
    for f in [
        "camera.json",
        "observations.json",
        "calibration.json",
        "heldout_levelled.png",
        "report.md",
        "overlays/view01.png",
    ] {
        assert!(dir.join("plumbline-demo").join(f).is_file(), "{f} written");
    }
    // The demo's files feed `calibrate` directly and give the same rotation.
    let d = dir.join("plumbline-demo");
    Cmd::calibrate(&d, "camera.json", "observations.json")
        .flag("--output", "again.json")
        .ok();
    let a = io::read_calibration(&d.join("calibration.json")).expect("demo calibration");
    let b = io::read_calibration(&d.join("again.json")).expect("calibrate output");
    // The demo's second round starts from its first estimate; a cold start lands on the same minimum.
    assert!(
        rotation_angle_between(&a.r_ic, &b.r_ic) < 1e-7,
        "{} vs {}",
        a.r_ic,
        b.r_ic
    );
}

/// The demo's folder is its own: one holding a user's files is refused before any work, nothing in
/// it changed (a demo written there replaced a `report.md` and `camera.json` of the user's, exit 0);
/// its own earlier folder is rerun into, a user's file added there kept; a folder a stopped run left
/// (only the marker) is taken; a file, a dangling link and a missing assets folder are named.
#[test]
fn the_demo_writes_only_into_its_own_folder() {
    let dir = TempDir::new("demo_dir");
    let mine = dir.join("mine");
    std::fs::create_dir_all(mine.join("overlays")).expect("dir");
    std::fs::write(mine.join("report.md"), "my notes").expect("notes");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", &mine)
        .fails(&["mine", "already holds files"]);
    assert_eq!(
        std::fs::read_to_string(mine.join("report.md")).expect("notes"),
        "my notes"
    );
    assert!(!mine.join("camera.json").exists(), "nothing written");
    let own = dir.join("own");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", &own)
        .ok();
    let listed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(own.join("report.json")).expect("json"))
            .expect("report.json");
    assert_eq!(listed["experiment"], "demo");
    assert!(
        listed["files"]
            .as_array()
            .expect("files")
            .iter()
            .any(|f| f == "overlays/view01.png"),
        "{listed}"
    );
    std::fs::write(own.join("again.json"), "{}").expect("user's file");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", &own)
        .ok();
    assert!(own.join("again.json").is_file(), "a user's file stays");
    let stopped = dir.join("stopped");
    std::fs::create_dir_all(&stopped).expect("dir");
    std::fs::write(
        stopped.join("report.partial.json"),
        r#"{"experiment": "demo", "complete": false, "files": ["camera.json"]}"#,
    )
    .expect("marker");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", &stopped)
        .ok();
    assert!(
        !stopped.join("report.partial.json").exists(),
        "marker swept"
    );
    // A demo's folder from before the demo listed its files (its report.md, no report.json) is
    // its own; with a file of the user's beside, it is not.
    let older = dir.join("older");
    std::fs::create_dir_all(older.join("overlays")).expect("dir");
    std::fs::write(
        older.join("report.md"),
        "```\nplumbline demo: calibrate from images, then level a held-out frame\n```\n",
    )
    .expect("report");
    std::fs::write(older.join("camera.json"), "{}").expect("camera");
    std::fs::write(older.join("notes.txt"), "mine").expect("notes");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", &older)
        .fails(&["older", "already holds files"]);
    std::fs::remove_file(older.join("notes.txt")).expect("remove");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", &older)
        .ok();
    assert!(older.join("report.json").is_file());
    std::fs::write(dir.join("afile"), "x").expect("file");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", dir.join("afile"))
        .fails(&["afile", "is a file"]);
    std::os::unix::fs::symlink(dir.join("nowhere"), dir.join("dangling")).expect("link");
    plumbline(dir.path())
        .arg("demo")
        .flag("--output", dir.join("dangling"))
        .fails(&["dangling", "symbolic link to nothing"]);
    plumbline(dir.path())
        .env("PLUMBLINE_ASSETS", dir.join("no-assets"))
        .arg("demo")
        .flag("--output", dir.join("z"))
        .fails(&["no-assets", "PLUMBLINE_ASSETS"]);
    assert!(!dir.join("z").exists(), "no empty folder left");
}

#[test]
fn calibrate_writes_the_contract_fields() {
    let dir = TempDir::new("cal");
    let (c, o) = system1_files(&dir, 1);
    Cmd::calibrate(dir.path(), &c, &o)
        .flag("--output", "cal.json")
        .ok();
    let text = std::fs::read_to_string(dir.join("cal.json")).expect("written");
    let v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    for key in [
        "R_ic",
        "covariance_rad2",
        "euler_convention",
        "euler_deg",
        "euler_std_deg",
        "residual_rms_px",
        "images_used",
        "lines_used",
        "lines_rejected",
        "rejected_lines",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    let cal = io::read_calibration(&dir.join("cal.json")).expect("reads back");
    let err = rotation_angle_between(&cal.r_ic, &synth::system1_r_ic());
    assert!(err.to_degrees() < 0.2);
    // With the paper's hint (eq. 19) as nine numbers, the same answer.
    Cmd::calibrate(dir.path(), "camera.json", "observations.json")
        .flag("--output", "hinted.json")
        .flag("--initial", "1,0,0,0,0,1,0,-1,0")
        .ok();
    let hinted = io::read_calibration(&dir.join("hinted.json")).expect("hinted");
    assert!((hinted.r_ic - cal.r_ic).norm() < 1e-9);
}

/// Runs calibrate with the given camera and observation texts; expects a clean failure and no output.
fn calibrate_fails(camera: &str, observations: &str, needles: &[&str]) -> String {
    let dir = TempDir::new("bad");
    dir.write("cam.json", camera);
    dir.write("obs.json", observations);
    let line = Cmd::calibrate(dir.path(), "cam.json", "obs.json")
        .flag("--output", "cal.json")
        .fails(needles);
    assert!(!dir.join("cal.json").exists(), "no output on failure");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .expect("list")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    line
}

const CAM: &str = r#"{"width": 4090, "height": 3072, "fx": 6428.2619, "fy": 6425.136,
    "cx": 2061.0438, "cy": 1546.1847, "distortion": {"model": "division", "lambda": -0.0994}}"#;

fn good_observations() -> String {
    let dir = TempDir::new("good");
    let (_, o) = system1_files(&dir, 2);
    std::fs::read_to_string(o).expect("read")
}

#[test]
fn bad_inputs_get_one_clear_line() {
    let obs = good_observations();
    // Malformed JSON.
    calibrate_fails("{\"width\": 4090,", &obs, &["cam.json", "invalid JSON"]);
    calibrate_fails(CAM, "{\"images\": [", &["obs.json", "invalid JSON"]);
    // Missing key, wrong type.
    calibrate_fails(
        &CAM.replace("\"fx\": 6428.2619,", ""),
        &obs,
        &["cam.json", "`fx`"],
    );
    calibrate_fails(
        CAM,
        &obs.replacen("\"theta_deg\"", "\"theta\"", 1),
        &["obs.json", "images[0].theta_deg"],
    );
    // NaN, negative focal length, impossible distortion.
    let nan_obs = obs.replacen("\"theta_deg\": ", "\"theta_deg\": \"NaN\", \"x\": ", 1);
    calibrate_fails(CAM, &nan_obs, &["obs.json", "theta_deg"]);
    calibrate_fails(
        &CAM.replace("6428.2619", "-6428.2619"),
        &obs,
        &["cam.json", "`fx`"],
    );
    calibrate_fails(
        &CAM.replace("-0.0994", "-40"),
        &obs,
        &["cam.json", "lambda"],
    );
    // An empty view name (every message about the view names it).
    let v: serde_json::Value = serde_json::from_str(&obs).expect("json");
    let mut bad = v.clone();
    bad["images"][1]["name"] = "".into();
    calibrate_fails(
        CAM,
        &bad.to_string(),
        &["obs.json", "images[1].name", "is empty"],
    );
    // Out-of-domain reading.
    let mut bad = v.clone();
    bad["images"][1]["theta_deg"] = 60.0.into();
    bad["images"][1]["phi_deg"] = 45.0.into();
    calibrate_fails(CAM, &bad.to_string(), &["obs.json", "view02", "domain"]);
    // A line outside the image.
    let mut bad = v.clone();
    bad["images"][2]["lines"][0] = serde_json::json!([10.0, 10.0, 9000.0, 20.0]);
    calibrate_fails(CAM, &bad.to_string(), &["view03", "line 1", "outside"]);
    // ... at 1e308: named short (printed in full it was 309 digits, a 735-byte line), and a reading
    // and a lambda likewise.
    bad["images"][2]["lines"][0] = serde_json::json!([1e308, 10.0, 9000.0, 20.0]);
    let line = calibrate_fails(CAM, &bad.to_string(), &["view03", "(1e308, 10)", "outside"]);
    assert!(line.len() < 200, "{line}");
    let mut bad = v.clone();
    bad["images"][1]["theta_deg"] = 1e300.into();
    let line = calibrate_fails(CAM, &bad.to_string(), &["view02", "theta=1e300°", "domain"]);
    assert!(line.len() < 300, "{line}");
    let line = calibrate_fails(&CAM.replace("-0.0994", "-1e300"), &obs, &["lambda=-1e300"]);
    assert!(line.len() < 300, "{line}");
    // Too few lines, too few views, degenerate tilts.
    let mut bad = v.clone();
    for img in bad["images"].as_array_mut().expect("images") {
        img["lines"] = serde_json::json!([]);
    }
    bad["images"][0]["lines"] = v["images"][0]["lines"].clone();
    calibrate_fails(CAM, &bad.to_string(), &["obs.json", "degenerate", "views"]);
    let mut bad = v.clone();
    for (i, img) in bad["images"]
        .as_array_mut()
        .expect("images")
        .iter_mut()
        .enumerate()
    {
        img["lines"] = serde_json::json!([v["images"][i]["lines"][0]]);
        if i >= 3 {
            img["lines"] = serde_json::json!([]);
        }
    }
    calibrate_fails(CAM, &bad.to_string(), &["degenerate", "line"]);
    let mut bad = v.clone();
    for img in bad["images"].as_array_mut().expect("images") {
        img["phi_deg"] = 0.0.into();
    }
    calibrate_fails(CAM, &bad.to_string(), &["degenerate"]);
}

#[test]
fn files_that_are_missing_or_unusable_are_named() {
    let dir = TempDir::new("files");
    let (c, o) = system1_files(&dir, 3);
    let (c, o) = (c.to_str().unwrap(), o.to_str().unwrap());
    let calibrate = |camera: &str| Cmd::calibrate(dir.path(), camera, o);
    calibrate("nope.json")
        .flag("--output", "x.json")
        .fails(&["nope.json"]);
    calibrate(c)
        .flag("--output", "no/such/dir/x.json")
        .fails(&["no/such/dir"]);
    // The output may never overwrite an input.
    let before = std::fs::read(o).expect("read");
    calibrate(c).flag("--output", o).fails(&["overwrite"]);
    assert_eq!(std::fs::read(o).expect("read"), before);
    // Binary garbage.
    std::fs::write(dir.join("garbage.json"), [0xff, 0xfe, 0x00, 0x12]).expect("write");
    calibrate("garbage.json")
        .flag("--output", "x.json")
        .fails(&["garbage.json", "UTF-8"]);
    calibrate(c)
        .flag("--output", "x.json")
        .flag("--initial", "1,2,3")
        .fails(&["--initial"]);
}

/// `{"R_ic": ...}` and nothing else: a calibration made by another tool.
fn r_ic_only(dir: &TempDir, name: &str, r: &nalgebra::Matrix3<f64>) -> std::path::PathBuf {
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| r[(i, j)]).collect())
        .collect();
    dir.write(name, &serde_json::json!({ "R_ic": rows }).to_string())
}

#[test]
fn a_calibration_holding_only_r_ic_is_enough_for_correct_detect_and_initial() {
    let dir = TempDir::new("ronly");
    let assets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene");
    let cam = assets.join("camera.json");
    let truth = synth::system1_r_ic();
    let only = r_ic_only(&dir, "only.json", &truth);
    // The same frame levelled with a full calibration file and with R_ic alone: identical output.
    let full = dir.join("full.json");
    let (c, o) = system1_files(&dir, 3);
    Cmd::calibrate(dir.path(), &c, &o)
        .flag("--output", &full)
        .ok();
    let full_r = io::read_calibration(&full).expect("full").r_ic;
    let full_only = r_ic_only(&dir, "full-only.json", &full_r);
    for (calib, out) in [(&full, "a.png"), (&full_only, "b.png")] {
        Cmd::correct(dir.path(), "cpu", &cam, calib, "1.5,-2")
            .io(assets.join("view01.jpg"), out)
            .ok();
    }
    let (a, b) = (
        std::fs::read(dir.join("a.png")).expect("a"),
        std::fs::read(dir.join("b.png")).expect("b"),
    );
    assert!(
        a == b,
        "R_ic alone must level exactly as the full file does"
    );
    // detect --calib with R_ic alone votes about the predicted point.
    Cmd::detect(dir.path(), &cam, [assets.join("view03.jpg")])
        .flag("--calib", &only)
        .flag("--readings", assets.join("readings.csv"))
        .flag("--output", "obs.json")
        .ok();
    let views = io::read_observations(&dir.join("obs.json")).expect("observations");
    assert!(views[0].lines.len() >= 10, "{} lines", views[0].lines.len());
    // calibrate --initial FILE with R_ic alone.
    Cmd::calibrate(dir.path(), &c, &o)
        .flag("--initial", &only)
        .flag("--output", "hinted.json")
        .ok();
    let hinted = io::read_calibration(&dir.join("hinted.json")).expect("hinted");
    assert!(rotation_angle_between(&hinted.r_ic, &full_r) < 1e-9);
}

#[test]
fn a_bad_setting_is_named_by_its_flag_and_its_value() {
    let dir = TempDir::new("setting");
    let assets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene");
    Cmd::detect(
        dir.path(),
        assets.join("camera.json"),
        [assets.join("view01.jpg")],
    )
    .flag("--min-length", "-5")
    .flag("--output", "obs.json")
    .fails(&["--min-length: minimum line length must be > 0, got -5"]);
    assert!(!dir.join("obs.json").exists(), "no output on a bad setting");
    // Lines of a pixel: refused as the flag's, not later by calibration as a line's.
    Cmd::detect(
        dir.path(),
        assets.join("camera.json"),
        [assets.join("view01.jpg")],
    )
    .flag("--min-length", "1")
    .flag("--output", "obs.json")
    .fails(&["--min-length: minimum line length must be at least 4 px"]);
    // A device is no image file, and is named as what it is.
    Cmd::detect(dir.path(), assets.join("camera.json"), ["/dev/null"])
        .flag("--output", "obs.json")
        .fails(&[
            "/dev/null",
            "is not a regular file or folder",
            "character device",
        ]);
    assert!(!dir.join("obs.json").exists(), "no output on a bad setting");
    let (c, o) = system1_files(&dir, 1);
    plumbline(dir.path())
        .arg("simulate")
        .flag("--camera", &c)
        .flag("--observations", &o)
        .flag("--images", "0")
        .flag("--output", "report")
        .fails(&["--images: the number of views per group must be at least 1, got 0"]);
    plumbline(dir.path())
        .arg("calibrate-camera")
        .flag("--board", "1x6")
        .flag("--square", "0.025")
        .flag("--output", "cam.json")
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/chessboard"))
        .fails(&["--board", "need at least 2x2 inner corners"]);
    let line = plumbline(dir.path())
        .arg("calibrate-camera")
        .flag("--board", "0x0")
        .flag("--square", "0.025")
        .flag("--output", "cam.json")
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/chessboard"))
        .fails(&["--board \"0x0\""]);
    assert!(!line.contains("--size"), "{line}");
}

#[test]
fn stdout_write_errors_are_reported_and_a_closed_pipe_ends_quietly() {
    use std::process::Stdio;
    let dir = TempDir::new("stdout");
    let (c, o) = system1_files(&dir, 2);
    let cmd = Cmd::calibrate(dir.path(), &c, &o).flag("--output", "cal.json");
    if let Ok(full) = std::fs::File::create("/dev/full") {
        let out = cmd
            .command()
            .stdout(full)
            .stderr(Stdio::piped())
            .output()
            .expect("run");
        crate::util::assert_clean_failure(&out, &["error:", "space"]);
    }
    let mut child = cmd
        .command()
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    drop(child.stdout.take()); // the reader goes away before plumbline writes its summary
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "exit {:?}", out.status.code());
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        dir.join("cal.json").is_file(),
        "the calibration is still written"
    );
}

// Issue 11: settings and files blamed on the wrong thing, errors printed twice or on two lines.

fn scene_assets() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene")
}

#[test]
fn flags_a_command_would_not_use_are_refused_not_ignored() {
    let dir = TempDir::new("unused");
    let scene = scene_assets();
    let calib = r_ic_only(&dir, "calib.json", &synth::system1_r_ic());
    let one = || {
        Cmd::correct(dir.path(), "cpu", scene.join("camera.json"), &calib, "1,1")
            .io(scene.join("view01.jpg"), "out.png")
    };
    for (flag, value) in [
        ("--report", Some("r.jsonl")),
        ("--skip-existing", None),
        ("--fps", Some("0")),
        ("--counts-scale", Some("1/3600")),
    ] {
        let cmd = match value {
            Some(v) => one().flag(flag, v),
            None => one().arg(flag),
        };
        cmd.fails(&[flag, "applies to a batch"]);
        assert!(!dir.join("out.png").exists() && !dir.join("r.jsonl").exists());
    }
    Cmd::correct(dir.path(), "cpu", scene.join("camera.json"), &calib, "1,1")
        .io(&scene, "levelled")
        .fails(&["--input", "is a folder", "--readings"]);
    // A batch by image name with one flag more.
    let batch_to = |out: &str| {
        plumbline(dir.path())
            .arg("correct")
            .flag("--backend", "cpu")
            .flag("--camera", scene.join("camera.json"))
            .flag("--calib", &calib)
            .flag("--readings", scene.join("readings.csv"))
            .io(&scene, out)
    };
    let batch = |flag: &str, value: &str| batch_to("levelled").flag(flag, value);
    // An --fps that is no rate is still refused.
    batch("--fps", "nan").fails(&["--fps", "finite number > 0"]);
    // A negative value is the flag's to judge, not taken for another flag by the parser.
    batch("--fps", "-30").fails(&["--fps", "finite number > 0"]);
    batch("--check-drift", "-1").fails(&["--check-drift", "degrees >= 0"]);
    // Readings by name time their frames themselves: --fps would be ignored.
    batch("--fps", "30").fails(&["--fps", "matches readings to frames by name"]);
    // A folder of frames under an image's name would be a trap for whatever reads it next.
    batch_to("levelled.png").fails(&["--output levelled.png", "give a folder"]);
    assert!(!dir.join("levelled.png").exists());
    assert!(!dir.join("levelled").exists());
    // A fraction with no denominator is no rate; a bad counts scale names its flag (it was blamed
    // on an "inclinometer scale").
    batch("--fps", "30/0").fails(&["--fps", "denominator is 0"]);
    batch("--counts-scale", "0").fails(&["--counts-scale"]);
    assert!(!dir.join("levelled").exists());
    // calibrate --observations: the detection flags would go unused.
    let (camera, observations) = system1_files(&dir, 3);
    Cmd::calibrate(dir.path(), &camera, &observations)
        .flag("--readings", scene.join("readings.csv"))
        .flag("--output", "calib_out.json")
        .fails(&["--readings", "applies to --images"]);
    // The lines of an observations file are used as they are: a minimum length would be ignored.
    Cmd::calibrate(dir.path(), &camera, &observations)
        .flag("--min-length", "100")
        .flag("--output", "calib_out.json")
        .fails(&["--min-length", "applies to --images"]);
    assert!(!dir.join("calib_out.json").exists());
}

#[test]
fn a_non_finite_alpha_is_refused_as_a_setting_not_blamed_on_the_image() {
    use plumbline::correct::{Corrector, CorrectorOptions};
    let cam = synth::street_camera();
    for alpha in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let options = CorrectorOptions {
            alpha: Some(alpha),
            ..CorrectorOptions::default()
        };
        match Corrector::on(
            cam,
            synth::system1_r_ic(),
            options,
            &plumbline::Backend::Cpu,
        ) {
            Err(plumbline::Error::Setting { field, message }) => {
                assert_eq!(field, "alpha");
                assert!(message.contains(&format!("{alpha}")), "{message}");
            }
            Err(e) => panic!("alpha {alpha}: not a setting error: {e}"),
            Ok(_) => panic!("alpha {alpha} accepted"),
        }
    }
    let dir = TempDir::new("alpha");
    let calib = r_ic_only(&dir, "calib.json", &synth::system1_r_ic());
    let with_alpha = |alpha: &str| {
        Cmd::correct(
            dir.path(),
            "cpu",
            scene_assets().join("camera.json"),
            &calib,
            "1.5,-2",
        )
        .io(scene_assets().join("view01.jpg"), "out.png")
        .flag("--alpha", alpha)
    };
    for bad in ["nan", "1°75'"] {
        let line = with_alpha(bad).fails(&["--alpha", bad, "not an angle"]);
        assert!(!line.contains("view01.jpg"), "blames the image: {line}");
        assert!(!line.contains("reading"), "blames the reading: {line}");
    }
    // Degrees-minutes-seconds, as --tilt reads them: 1°30' is 1.5 degrees.
    let homography = |alpha: &str, name: &str| {
        with_alpha(alpha).flag("--homography-out", name).ok();
        std::fs::read_to_string(dir.join(name)).expect("homography written")
    };
    assert_eq!(
        homography("1°30'", "dms.json"),
        homography("1.5", "decimal.json")
    );
    std::fs::remove_file(dir.join("out.png")).expect("out.png written");
    // More than a turn is a unit slip, named as the flag's, never blamed on the reading.
    let line = with_alpha("1e9").fails(&["--alpha", "within a turn"]);
    assert!(!line.contains("reading"), "blames the reading: {line}");
    assert!(!dir.join("out.png").exists());
}

#[test]
fn an_oversized_warp_size_is_refused_as_a_setting_before_anything_else() {
    use plumbline::warp::{WarpMap, MAX_OUTPUT_PIXELS};
    let singular = nalgebra::Matrix3::zeros();
    for (size, needle) in [
        (
            (100_000, 100_000),
            "output size 100000x100000 is over the largest side 65536".to_string(),
        ),
        ((0, 10), "output size 0x10".to_string()),
        ((65_536, 65_536), format!("{MAX_OUTPUT_PIXELS}")),
    ] {
        // The size is checked before the (singular) homography and the (empty) input size.
        for result in [
            WarpMap::homography(&singular, (0, 0), size),
            WarpMap::correction(&synth::street_camera(), &singular, size),
        ] {
            match result {
                Err(plumbline::Error::Setting { field, message }) => {
                    assert_eq!(field, "size");
                    assert!(message.contains(&needle), "{message} lacks {needle}");
                }
                other => panic!("{size:?}: {other:?}"),
            }
        }
    }
    let dir = TempDir::new("warpsize");
    let h = dir.write("h.json", r#"{"H": [[1,0,0],[0,1,0],[0,0,1]]}"#);
    Cmd::warp(dir.path(), "cpu", &h)
        .io(scene_assets().join("view01.jpg"), "out.png")
        .flag("--size", "100000x100000")
        .fails(&["output size 100000x100000 is over the largest side 65536"]);
    assert!(!dir.join("out.png").exists());
}

/// What a canvas error suggests instead: the text after its last "use ".
fn suggestion(message: &str) -> &str {
    message.rsplit_once("use ").map(|(_, s)| s).unwrap_or("")
}

#[test]
fn a_failing_canvas_never_suggests_itself() {
    use plumbline::geometry::rotation::rot_x;
    use plumbline::warp::canvas::{plan_canvas, Canvas};
    let cam = synth::street_camera();
    let (mut fit_failures, mut crop_failures) = (0, 0);
    for deg in (0..90).step_by(5) {
        let h12 = cam.k() * rot_x(f64::from(deg).to_radians()) * cam.k_inv();
        for (canvas, name) in [(Canvas::Fit, "fit"), (Canvas::Crop, "crop")] {
            if let Err(e) = plan_canvas(&cam, &h12, canvas) {
                let text = e.to_string();
                let s = suggestion(&text);
                assert!(!s.is_empty(), "{name} at {deg}°: no suggestion in {text}");
                assert!(
                    !s.contains(name),
                    "{name} at {deg}° suggests itself: {text}"
                );
                if canvas == Canvas::Fit {
                    fit_failures += 1;
                } else {
                    crop_failures += 1;
                }
            }
        }
    }
    assert!(fit_failures > 0 && crop_failures > 0, "no canvas failed");
    // Through the tool: `--crop` on a frame tilted towards the horizon.
    let dir = TempDir::new("cropfail");
    let calib = r_ic_only(&dir, "calib.json", &synth::system1_r_ic());
    let line = Cmd::correct(
        dir.path(),
        "cpu",
        scene_assets().join("camera.json"),
        &calib,
        "0,80",
    )
    .io(scene_assets().join("view01.jpg"), "out.png")
    .arg("--crop")
    .fails(&["crop"]);
    assert!(!suggestion(&line).contains("crop"), "{line}");
}

#[test]
fn an_implausible_camera_is_blamed_on_the_camera_file() {
    let dir = TempDir::new("implausible");
    let calib = r_ic_only(&dir, "calib.json", &synth::system1_r_ic());
    let good = std::fs::read_to_string(scene_assets().join("camera.json")).expect("camera");
    let v: serde_json::Value = serde_json::from_str(&good).expect("json");
    for (key, value) in [("fx", 1e300), ("cx", 1e7)] {
        let mut bad = v.clone();
        bad[key] = value.into();
        dir.write("cam.json", &bad.to_string());
        let line = Cmd::correct(dir.path(), "cpu", "cam.json", &calib, "1.5,-2")
            .io(scene_assets().join("view01.jpg"), "out.png")
            .fails(&["cam.json", &format!("`{key}`")]);
        assert!(!line.contains("view01.jpg"), "blames the image: {line}");
    }
}

#[test]
fn os_errors_print_once_on_one_line() {
    let dir = TempDir::new("oserr");
    let (c, o) = system1_files(&dir, 4);
    let not_a_dir = dir.write("plain.txt", "not a folder");
    let readings = dir.write("readings.csv", "image,theta,phi\na.png,1,2\n");
    let calib = r_ic_only(&dir, "calib.json", &synth::system1_r_ic());
    let runs = [
        Cmd::calibrate(dir.path(), "missing.json", &o).flag("--output", "cal.json"),
        Cmd::calibrate(dir.path(), &c, "missing-obs.json").flag("--output", "cal.json"),
        Cmd::correct(dir.path(), "cpu", &c, "missing-calib.json", "1,2")
            .io(scene_assets().join("view01.jpg"), "out.png"),
        Cmd::warp(dir.path(), "cpu", "missing-h.json")
            .io(scene_assets().join("view01.jpg"), "out.png"),
        // A folder that cannot be listed: a plain file given as the input folder.
        Cmd::new(dir.path())
            .arg("correct")
            .flag("--backend", "cpu")
            .flag("--camera", &c)
            .flag("--calib", &calib)
            .flag("--readings", &readings)
            .io(&not_a_dir, dir.join("out")),
        Cmd::import_camera(dir.path(), "missing.yml", "cam.json"),
    ];
    for cmd in runs {
        let line = cmd.fails(&["(os error"]);
        assert_eq!(line.matches("(os error").count(), 1, "{line}");
        let text = line.split(": ").collect::<Vec<_>>();
        let mut seen = std::collections::HashSet::new();
        for part in &text[1..] {
            assert!(seen.insert(*part), "{part:?} twice in {line}");
        }
    }
    // An output folder that does not exist: said once.
    let line = Cmd::calibrate(dir.path(), &c, &o)
        .flag("--output", "no/such/dir/cal.json")
        .fails(&["no/such/dir"]);
    assert_eq!(line.matches("does not exist").count(), 1, "{line}");
    // A file where the output's folder should be: said as such.
    std::fs::write(dir.join("afile"), "x").expect("file");
    Cmd::calibrate(dir.path(), &c, &o)
        .flag("--output", "afile/cal.json")
        .fails(&["output folder afile is not a folder"]);
}

/// Nine numbers given as `--initial` must be a rotation (to what typing allows): twice one
/// (determinant 8) was taken and orthonormalised silently, while determinant -1 was refused.
#[test]
fn an_initial_that_is_not_a_rotation_is_refused() {
    let dir = TempDir::new("initial");
    let (cam, obs) = system1_files(&dir, 3);
    let run = |initial: &str| {
        Cmd::calibrate(dir.path(), &cam, &obs)
            .flag("--initial", initial)
            .flag("--output", dir.join("cal.json"))
    };
    run("2,0,0,0,0,2,0,-2,0").fails(&["--initial", "not a rotation matrix", "det = 8.000"]);
    run("1,0,0,0,0,1,0,1,0").fails(&["not a rotation matrix", "det = -1.000"]);
    // Typed to four decimals, a rotation is one.
    run("0.7071,0.7071,0,0,0,1,0.7071,-0.7071,0").ok();
}
