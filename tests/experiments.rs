//! `plumbline simulate`, `evaluate` and `compare` on real files (the scene assets and synthetic
//! System 1 observations): their reports exist and hold what the paper's section 5 holds, with
//! the accuracy the issue asks: the proposed method's correction error E <= `MAX_E_PX` and below all
//! three baselines, and simulate's standard deviations under the paper's Table 5 on the same noise.

use std::path::{Path, PathBuf};

use plumbline::io;
use plumbline::synth::{self, SceneOptions};

use crate::util::{plumbline, Cmd, TempDir};

/// The paper's correction error of the proposed method (Table 7), pixels.
const MAX_E_PX: f64 = 0.5;
/// Median and largest lean from the vertical of the held-out frames' plumb lines after levelling
/// (the shortest lines, 60 px, put 1 px of endpoint error at about 1 degree).
const MAX_MEDIAN_LEAN_DEG: f64 = 0.1;
const MAX_LEAN_DEG: f64 = 1.0;

fn scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene")
}

/// `SUBCOMMAND --backend cpu` on the scene assets: their camera, all twelve views and their readings.
fn on_scene(dir: &Path, subcommand: &str) -> Cmd {
    Cmd::on_images(
        dir,
        subcommand,
        scene().join("camera.json"),
        [scene()],
        scene().join("readings.csv"),
    )
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .expect("json")
}

fn assert_png(p: &Path) {
    let img = plumbline::image::read_image(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(
        img.width >= 300 && img.height >= 200,
        "{} is {}x{}",
        p.display(),
        img.width,
        img.height
    );
}

#[test]
fn simulate_on_observations_writes_table5_and_figure11_under_the_papers_spread() {
    let dir = TempDir::new("sim");
    let cam = synth::system1_camera(true);
    let (views, _) = synth::synthetic_observations(
        &cam,
        &synth::system1_r_ic(),
        &synth::system1_readings(),
        &SceneOptions {
            noise_px: 0.0,
            ..SceneOptions::default()
        },
        3,
    )
    .expect("views");
    let c = dir.join("camera.json");
    let o = dir.join("obs.json");
    io::write_camera(&c, &cam).expect("camera");
    io::write_observations(&o, &views).expect("observations");
    let out = dir.join("report");
    plumbline(dir.path())
        .arg("simulate")
        .flag("--camera", &c)
        .flag("--observations", &o)
        .flag("--output", &out)
        .ok();
    let r = json(&out.join("report.json"));
    let table = r["table5"].as_array().expect("table5");
    assert_eq!(table.len(), 5, "five groups");
    for g in table {
        assert_eq!(
            g["euler_deg"].as_array().expect("angles").len(),
            10,
            "ten repetitions per group"
        );
    }
    let avg: Vec<f64> = r["average_std_deg"]
        .as_array()
        .expect("avg")
        .iter()
        .map(|v| v.as_f64().expect("f64"))
        .collect();
    let paper = [0.9276, 0.4029, 1.0732];
    for (a, p) in avg.iter().zip(paper) {
        assert!(
            *a < p / 2.0,
            "average std {avg:?} not well under the paper's {paper:?}"
        );
    }
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for needle in ["Table 5 (a)", "Table 5 (b)", "AVE", "Figure 11"] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
    assert_png(&out.join("figure11_euler.png"));
}

#[test]
fn simulate_on_rendered_scenes_knows_the_truth() {
    let dir = TempDir::new("simr");
    let out = dir.join("report");
    plumbline(dir.path())
        .arg("simulate")
        .flag("--backend", "cpu")
        .flag("--camera", scene().join("camera.json"))
        .flag("--repetitions", "3")
        .flag("--output", &out)
        .ok();
    let r = json(&out.join("report.json"));
    assert!(r["truth_euler_deg"].is_array());
    let worst = r["worst_error_deg"].as_f64().expect("worst error");
    assert!(worst < 2.0, "worst repetition {worst}° from the truth");
}

/// `evaluate` on a camera mounted rolled 90° (portrait): Table 6's lines before levelling were
/// found about the image vertical, which holds the scene's horizontals there, and were listed as
/// plumb lines levelled to horizontal (the frames themselves levelled right). They are found about
/// the vanishing point the calibration predicts now, and every one stands vertical after.
#[test]
fn evaluate_lists_a_rolled_cameras_plumb_lines_in_table_6() {
    use plumbline::geometry::rotation::rot_z;
    use plumbline::image::{write_image, PixelFormat};
    use plumbline::render::FacadeScene;
    let dir = TempDir::new("eval_rolled");
    let cam = synth::street_camera();
    let rolled = synth::system1_r_ic() * rot_z(90f64.to_radians());
    let views = dir.join("views");
    std::fs::create_dir_all(&views).expect("views");
    let mut csv = String::from("image,theta,phi\n");
    for i in 0..9 {
        let reading = synth::system1_readings()[i];
        let img = FacadeScene::street(3000 + i as u64)
            .render(&cam, &rolled, &reading, PixelFormat::Gray8, i as u64)
            .expect("render");
        write_image(&img, &views.join(format!("v{i}.png"))).expect("write");
        csv.push_str(&format!(
            "v{i}.png,{},{}\n",
            reading.theta_deg, reading.phi_deg
        ));
    }
    let camera_file = dir.join("camera.json");
    io::write_camera(&camera_file, &cam).expect("camera");
    let readings = dir.write("readings.csv", &csv);
    let out = dir.join("report");
    Cmd::on_images(dir.path(), "evaluate", &camera_file, [&views], &readings)
        .flag("--output", &out)
        .ok();
    let r = json(&out.join("report.json"));
    let mut leans = Vec::new();
    for h in r["held_out"].as_array().expect("held out") {
        for l in h["lines"].as_array().expect("lines") {
            let after = l["angle_after_deg"].as_f64().expect("angle");
            leans.push((after.abs() - 90.0).abs());
        }
    }
    assert!(leans.len() >= 10, "{} lines in Table 6", leans.len());
    leans.sort_by(f64::total_cmp);
    let (median, worst) = (leans[leans.len() / 2], leans[leans.len() - 1]);
    assert!(median < MAX_MEDIAN_LEAN_DEG, "median lean {median}°");
    assert!(
        worst < MAX_LEAN_DEG,
        "a listed line leans {worst}° after levelling"
    );
}

#[test]
fn evaluate_levels_the_held_out_frames_to_within_half_a_pixel() {
    let dir = TempDir::new("eval");
    let out = dir.join("report");
    on_scene(dir.path(), "evaluate").flag("--output", &out).ok();
    let r = json(&out.join("report.json"));
    let e = r["correction_error_px"].as_f64().expect("E");
    assert!(e <= MAX_E_PX, "E = {e} px");
    let held = r["held_out"].as_array().expect("held out");
    assert_eq!(held.len(), 4, "a third of 12 images");
    assert_eq!(r["calibration_images"].as_array().expect("calib").len(), 8);
    let mut leans = Vec::new();
    for h in held {
        let lines = h["lines"].as_array().expect("lines");
        assert!(!lines.is_empty());
        for l in lines {
            let after = l["angle_after_deg"].as_f64().expect("angle");
            leans.push((after.abs() - 90.0).abs());
        }
    }
    leans.sort_by(f64::total_cmp);
    let (median, worst) = (leans[leans.len() / 2], leans[leans.len() - 1]);
    assert!(
        median < MAX_MEDIAN_LEAN_DEG,
        "median lean {median}° after levelling"
    );
    assert!(
        worst < MAX_LEAN_DEG,
        "a plumb line leans {worst}° after levelling"
    );
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for needle in ["Table 6 (a)", "eq. 30", "Figure 12", "Table 3"] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
    assert_png(&out.join("line_angles.png"));
    assert_png(&out.join("overlays/view03_after.png"));

    // Rerun on six of the views into the same folder: the earlier run's frames of view09 and view12
    // are gone (they would read as part of the new report), a file of the user's stays.
    let listed = |r: &serde_json::Value| -> Vec<String> {
        r["files"]
            .as_array()
            .expect("files")
            .iter()
            .map(|f| f.as_str().expect("name").to_string())
            .collect()
    };
    assert!(listed(&r).contains(&"overlays/view12_before.png".to_string()));
    std::fs::write(out.join("notes.txt"), "mine").expect("notes");
    let six = dir.join("six");
    std::fs::create_dir_all(&six).expect("dir");
    for i in 1..=6 {
        let f = format!("view{i:02}.jpg");
        std::fs::copy(scene().join(&f), six.join(&f)).expect("copy");
    }
    Cmd::on_images(
        dir.path(),
        "evaluate",
        scene().join("camera.json"),
        [&six],
        scene().join("readings.csv"),
    )
    .flag("--output", &out)
    .ok();
    let r = json(&out.join("report.json"));
    for f in listed(&r) {
        assert!(out.join(&f).is_file(), "{f} listed but missing");
    }
    for stale in [
        "view09_levelled.png",
        "view12_levelled.png",
        "overlays/view09_before.png",
        "overlays/view12_after.png",
    ] {
        assert!(!out.join(stale).exists(), "{stale} of the earlier run left");
    }
    assert!(out.join("view06_levelled.png").is_file());
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).expect("notes"),
        "mine"
    );
    // A simulate report is not written over an evaluate one.
    plumbline(dir.path())
        .arg("simulate")
        .flag("--camera", scene().join("camera.json"))
        .flag("--output", &out)
        .fails(&["report of `evaluate`", "new or empty folder"]);
}

#[test]
fn compare_ranks_the_proposed_method_first() {
    let dir = TempDir::new("cmp");
    let out = dir.join("report");
    on_scene(dir.path(), "compare").flag("--output", &out).ok();
    let r = json(&out.join("report.json"));
    let methods = r["methods"].as_array().expect("methods");
    let names: Vec<&str> = methods
        .iter()
        .map(|m| m["name"].as_str().expect("name"))
        .collect();
    assert_eq!(names, ["proposed", "pca", "hough", "radon"]);
    let e: Vec<f64> = methods
        .iter()
        .map(|m| m["correction_error_px"].as_f64().expect("E"))
        .collect();
    assert!(e[0] <= MAX_E_PX, "proposed E = {}", e[0]);
    for (n, v) in names.iter().zip(&e).skip(1) {
        assert!(e[0] < *v, "proposed E {} not below {n}'s {v}", e[0]);
    }
    for m in methods {
        assert!(m["time_s"].as_f64().expect("time") > 0.0);
    }
    for method in names {
        for frame in ["view03.jpg", "view06.jpg", "view09.jpg", "view12.jpg"] {
            assert!(
                out.join(method).join(frame).is_file(),
                "{method}/{frame} written"
            );
        }
    }
    assert_png(&out.join("table7_comparison.png"));
    assert!(std::fs::read_to_string(out.join("report.md"))
        .expect("md")
        .contains("Table 7"));
}

#[test]
fn experiment_commands_refuse_bad_input_clearly() {
    let dir = TempDir::new("expbad");
    let cam = scene().join("camera.json");
    let out = dir.join("r");
    let simulate = |flag: &str, value: &str| {
        plumbline(dir.path())
            .arg("simulate")
            .flag("--camera", &cam)
            .flag(flag, value)
            .flag("--output", &out)
    };
    simulate("--groups", "0").fails(&["--groups"]);
    // One repetition has no standard deviation: refused, never reported as 0.
    simulate("--repetitions", "1").fails(&["--repetitions", "at least 2"]);
    assert!(!out.exists(), "nothing written");
    // A line off the camera's image is the file's fault, named before any noise is added (each
    // calibration blamed a noisy endpoint clamped onto the border).
    let far = dir.write(
        "far.json",
        r#"{"images": [{"name": "a.jpg", "theta_deg": 1, "phi_deg": 2,
                        "lines": [[100, 10, 100, 1e6]]}]}"#,
    );
    simulate("--observations", far.to_str().expect("utf-8")).fails(&[
        "--observations",
        "a.jpg",
        "line 1",
        "lies outside",
    ]);
    assert!(!out.exists(), "nothing written");
    // A folder of the user's own files is not a report folder: nothing in it is overwritten.
    let mine = dir.join("mine");
    std::fs::create_dir_all(&mine).expect("dir");
    std::fs::write(mine.join("report.md"), "my notes").expect("notes");
    for command in ["evaluate", "compare"] {
        on_scene(dir.path(), command)
            .flag("--output", &mine)
            .fails(&["already holds files", "no report.json"]);
    }
    plumbline(dir.path())
        .arg("simulate")
        .flag("--camera", &cam)
        .flag("--output", &mine)
        .fails(&["already holds files"]);
    assert_eq!(
        std::fs::read_to_string(mine.join("report.md")).expect("notes"),
        "my notes"
    );
    assert_eq!(std::fs::read_dir(&mine).expect("dir").count(), 1);
    simulate("--noise-px", "NaN").fails(&["--noise-px"]);
    // Three images leave two to calibrate, fewer than a calibration needs: the count is named
    // (it said "two views cannot fix the mounting" of the three given).
    let few = dir.join("few");
    std::fs::create_dir_all(&few).expect("dir");
    for f in ["view01.jpg", "view02.jpg", "view03.jpg"] {
        std::fs::copy(scene().join(f), few.join(f)).expect("copy");
    }
    Cmd::on_images(
        dir.path(),
        "evaluate",
        &cam,
        [&few],
        scene().join("readings.csv"),
    )
    .flag("--output", &out)
    .fails(&["at least 4 images, got 3", "2 here", "needs 3 views"]);
    assert!(!out.exists(), "a refused evaluate left its report folder");
    let csv = dir.write("readings.csv", "image,theta,phi\nview01.jpg,1,2\n");
    Cmd::on_images(dir.path(), "compare", &cam, [scene()], &csv)
        .flag("--output", &out)
        .fails(&["view02.jpg"]);
    // Three views whose readings cannot fix the mount: compare refuses before any folder.
    let csv = dir.write(
        "line.csv",
        "image,theta,phi\nview01.jpg,1,0\nview02.jpg,2,0\nview03.jpg,3,0\n",
    );
    let three = dir.join("three");
    std::fs::create_dir_all(&three).expect("dir");
    for f in ["view01.jpg", "view02.jpg", "view03.jpg"] {
        std::fs::copy(scene().join(f), three.join(f)).expect("copy");
    }
    for command in ["compare", "evaluate"] {
        Cmd::on_images(dir.path(), command, &cam, [&three], &csv)
            .flag("--output", &out)
            .fails(&["degenerate"]);
        assert!(!out.exists(), "a refused {command} left its report folder");
    }
}

#[test]
fn simulate_refuses_more_views_per_group_than_the_views_with_lines() {
    use plumbline::experiments::simulate::{simulate, SimulateOptions};
    let cam = synth::system1_camera(true);
    let (mut views, _) = synth::synthetic_observations(
        &cam,
        &synth::system1_r_ic(),
        &synth::system1_readings(),
        &SceneOptions::default(),
        5,
    )
    .expect("scene");
    assert_eq!(views.len(), 12);
    let options = |m: usize| SimulateOptions {
        groups: 1,
        images_per_group: m,
        repetitions: 2,
        ..SimulateOptions::default()
    };
    match simulate(&cam, &views, None, &options(1000), |_, _| {}) {
        Err(plumbline::Error::Setting { field, message }) => {
            assert_eq!(field, "images_per_group");
            assert!(
                message.contains("(1000)") && message.contains("12 views"),
                "{message}"
            );
        }
        other => panic!("1000 views per group of 12: {other:?}"),
    }
    // A view without lines is no view to group.
    views[0].lines.clear();
    match simulate(&cam, &views, None, &options(12), |_, _| {}) {
        Err(plumbline::Error::Setting { field, message }) => {
            assert_eq!(field, "images_per_group");
            assert!(
                message.contains("(12)") && message.contains("11 views"),
                "{message}"
            );
        }
        other => panic!("12 views per group of 11: {other:?}"),
    }
    let sim = simulate(&cam, &views, None, &options(11), |_, _| {}).expect("11 of 11");
    assert_eq!(sim.groups[0].images.len(), 11);
    assert!(!sim.groups[0].images.contains(&views[0].name));
    // Through the tool: the flag and the value, no report.
    let dir = TempDir::new("simmany");
    let obs = dir.join("obs.json");
    let c = dir.join("cam.json");
    io::write_camera(&c, &cam).expect("camera");
    io::write_observations(&obs, &views).expect("observations");
    let out = dir.join("report");
    plumbline(dir.path())
        .arg("simulate")
        .flag("--camera", &c)
        .flag("--observations", &obs)
        .flag("--images", "1000")
        .flag("--output", &out)
        .fails(&["--images", "(1000)", "exceeds the 11 views"]);
    assert!(!out.join("report.md").exists());
}

/// Held-out frames that would corrupt the report are refused before it is made: one whose reading
/// levels it off the canvas (written black, it dropped out of E unseen), one of another size
/// (named), two of one stem (their files overwrote each other). A run that fails once the folder is
/// made, because no levelled held-out frame shows a plumb line (E undefined), takes its files back.
#[test]
fn evaluate_and_compare_refuse_held_out_frames_that_would_corrupt_the_report() {
    use plumbline::image::{read_image, write_image, Image, PixelFormat};
    let dir = TempDir::new("heldbad");
    let readings = std::fs::read_to_string(scene().join("readings.csv")).expect("csv");
    // view03.jpg is the first held-out frame (every third, in name order).
    let off = readings
        .lines()
        .map(|l| match l.starts_with("view03.jpg,") {
            true => "view03.jpg,0,85".to_string(),
            false => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let off = dir.write("off.csv", &off);
    for command in ["evaluate", "compare"] {
        let out = dir.join(&format!("{command}-off"));
        Cmd::on_images(
            dir.path(),
            command,
            scene().join("camera.json"),
            [scene()],
            &off,
        )
        .flag("--output", &out)
        .fails(&["held-out frame view03.jpg", "no pixel of the input"]);
        assert!(!out.exists(), "{command}: a report folder was left");
    }
    // The scene's views, the held-out ones flat grey (no line), or one of another size.
    fn copy(dir: &TempDir, name: &str, held: impl Fn(&Image) -> Image) -> PathBuf {
        let folder = dir.join(name);
        std::fs::create_dir_all(&folder).expect("dir");
        for i in 1..=12 {
            let view = format!("view{i:02}.jpg");
            let img = read_image(&scene().join(&view)).expect("view");
            let img = if i % 3 == 0 { held(&img) } else { img };
            write_image(&img, &folder.join(&view)).expect("write");
        }
        folder
    }
    let flat = copy(&dir, "flat", |img| {
        let mut f = Image::new(img.width, img.height, PixelFormat::Gray8);
        f.data.fill(128);
        f
    });
    let sized = copy(&dir, "sized", |img| {
        Image::new(img.width / 2, img.height / 2, PixelFormat::Gray8)
    });
    // A reading that names no image of the folder is left unused, and said so.
    let ghost = dir.write("ghost.csv", &format!("{readings}ghost.jpg,1.0,2.0\n"));
    let o = Cmd::on_images(
        dir.path(),
        "evaluate",
        scene().join("camera.json"),
        [scene()],
        &ghost,
    )
    .flag("--output", dir.join("ghost-report"))
    .ok();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("reading(s) name no frame") && stderr.contains("ghost.jpg"),
        "{stderr}"
    );
    let csv = scene().join("readings.csv");
    for command in ["evaluate", "compare"] {
        let out = dir.join(&format!("{command}-flat"));
        Cmd::on_images(
            dir.path(),
            command,
            scene().join("camera.json"),
            [&flat],
            &csv,
        )
        .flag("--output", &out)
        .fails(&["no plumb line", "E is undefined"]);
        assert!(!out.exists(), "{command}: the failed report was left");
        let out = dir.join(&format!("{command}-sized"));
        Cmd::on_images(
            dir.path(),
            command,
            scene().join("camera.json"),
            [&sized],
            &csv,
        )
        .flag("--output", &out)
        .fails(&["view03.jpg", "but the camera file describes"]);
        assert!(!out.exists(), "{command}: a report folder was left");
    }
}
