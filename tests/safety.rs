//! Issue 11: nothing a user gives can make plumbline overwrite an input, and nothing it writes is
//! left half-done: every secondary output goes through the output policy, a batch writes a frame and
//! its sidecar together, special files in a batch are named, and a stopped run leaves no temporaries.

use std::path::{Path, PathBuf};

use plumbline::io::TEMP_MARKER;

use crate::util::{plumbline, Cmd, TempDir};

/// How long a stopped batch may take to exit after SIGTERM, seconds.
const SIGNAL_EXIT_S: f64 = 5.0;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene")
}

/// A copy of the scene assets (camera, readings, the twelve views) in `dir/scene`.
fn scene_copy(dir: &TempDir) -> PathBuf {
    let to = dir.join("scene");
    std::fs::create_dir_all(&to).expect("dir");
    for e in std::fs::read_dir(assets()).expect("assets").flatten() {
        if e.path().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
        }
    }
    to
}

/// Every file under `dir` with its bytes, to check that a refused run changed nothing.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let bytes = std::fs::read(&p).unwrap_or_default();
                out.push((p, bytes));
            }
        }
    }
    out.sort();
    out
}

/// Runs `cmd`, which must be refused with `needles`, and checks that nothing under `dir` changed.
fn refused_unchanged(dir: &Path, cmd: Cmd, needles: &[&str]) {
    let before = snapshot(dir);
    cmd.fails(needles);
    assert!(
        snapshot(dir) == before,
        "a refused run changed files under {dir:?}"
    );
}

fn r_ic_file(dir: &TempDir) -> PathBuf {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(assets().join("truth.json")).expect("truth"))
            .expect("json");
    dir.write(
        "calib.json",
        &serde_json::json!({ "R_ic": v["R_ic"] }).to_string(),
    )
}

#[test]
fn secondary_outputs_never_overwrite_inputs() {
    let dir = TempDir::new("secondary");
    let scene = scene_copy(&dir);
    let cam = scene.join("camera.json");
    let csv = scene.join("readings.csv");
    let view = scene.join("view01.jpg");
    let calib = r_ic_file(&dir);
    // calibrate --images ... --observations-out onto the camera file.
    refused_unchanged(
        dir.path(),
        Cmd::on_images(dir.path(), "calibrate", &cam, [&view], &csv)
            .flag("--observations-out", &cam)
            .flag("--output", dir.join("cal.json")),
        &["camera.json", "would overwrite the input"],
    );
    // correct --homography-out onto the input frame.
    refused_unchanged(
        dir.path(),
        Cmd::correct(dir.path(), "cpu", &cam, &calib, "1,2")
            .io(&view, dir.join("out.png"))
            .flag("--homography-out", &view),
        &["view01.jpg", "would overwrite the input"],
    );
    // detect --output onto an input image.
    refused_unchanged(
        dir.path(),
        Cmd::detect(dir.path(), &cam, [&view]).flag("--output", &view),
        &["would overwrite the input"],
    );
    // detect --overlay onto the images' own folder (its PNGs would land among the inputs).
    refused_unchanged(
        dir.path(),
        Cmd::detect(dir.path(), &cam, [&view])
            .flag("--output", dir.join("obs.json"))
            .flag("--overlay", &scene),
        &["holding the input"],
    );
    // ... and onto a folder holding only a link to an image elsewhere: an overlay written there
    // under the link's name would replace the link.
    let links = dir.join("links");
    std::fs::create_dir_all(&links).expect("dir");
    let link = links.join("view01.jpg");
    std::os::unix::fs::symlink(&view, &link).expect("symlink");
    Cmd::detect(dir.path(), &cam, [&link])
        .flag("--output", dir.join("obs.json"))
        .flag("--overlay", &links)
        .fails(&["links: is a folder holding the input", "view01.jpg"]);
    assert!(std::fs::symlink_metadata(&link)
        .expect("link")
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read_dir(&links).expect("dir").count(), 1);
    // compare --output onto the images.
    refused_unchanged(
        dir.path(),
        Cmd::on_images(dir.path(), "compare", &cam, [&scene], &csv).flag("--output", &scene),
        &["scene: is", "write outputs elsewhere"],
    );
    // calibrate --initial X --output X.
    let (obs, _) = (dir.join("obs.json"), ());
    Cmd::detect(dir.path(), &cam, [&scene])
        .flag("--readings", &csv)
        .flag("--output", &obs)
        .ok();
    refused_unchanged(
        dir.path(),
        Cmd::calibrate(dir.path(), &cam, &obs)
            .flag("--initial", &calib)
            .flag("--output", &calib),
        &["calib.json", "would overwrite the input"],
    );
    // A batch whose --calib lies inside its output folder.
    let out_dir = dir.join("levelled");
    std::fs::create_dir_all(&out_dir).expect("out dir");
    let inner_calib = out_dir.join("calib.json");
    std::fs::copy(&calib, &inner_calib).expect("copy calib");
    refused_unchanged(
        dir.path(),
        plumbline(dir.path())
            .arg("correct")
            .flag("--backend", "cpu")
            .flag("--camera", &cam)
            .flag("--calib", &inner_calib)
            .flag("--readings", &csv)
            .io(&scene, &out_dir),
        &["holding the input"],
    );
    // An output inside an input folder, and the same output given twice.
    refused_unchanged(
        dir.path(),
        Cmd::detect(dir.path(), &cam, [&scene]).flag("--output", scene.join("obs.json")),
        &["lies inside the input folder"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::on_images(dir.path(), "calibrate", &cam, [&view], &csv)
            .flag("--observations-out", dir.join("x.json"))
            .flag("--output", dir.join(".").join("x.json")),
        &["also given as the output"],
    );
    // Through `..` and a symlink to the input.
    let link = dir.join("link.jpg");
    std::os::unix::fs::symlink(&view, &link).expect("symlink");
    refused_unchanged(
        dir.path(),
        Cmd::correct(dir.path(), "cpu", &cam, &calib, "1,2")
            .io(&view, scene.join("..").join("scene").join("view01.jpg")),
        &["would overwrite the input"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::correct(dir.path(), "cpu", &cam, &calib, "1,2").io(&view, &link),
        &["would overwrite the input"],
    );
}

/// The image files and sidecars of a batch's output folder, and any temporaries left there.
fn batch_outputs(dir: &Path) -> (Vec<String>, Vec<String>, Vec<String>) {
    let (mut frames, mut sidecars, mut temps) = (Vec::new(), Vec::new(), Vec::new());
    for e in std::fs::read_dir(dir).expect("out").flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if n.contains(TEMP_MARKER) || n.contains(".tmp") {
            temps.push(n);
        } else if let Some(stem) = n.strip_suffix(".homography.json") {
            sidecars.push(stem.to_string());
        } else {
            frames.push(n.trim_end_matches(".jpg").to_string());
        }
    }
    frames.sort();
    sidecars.sort();
    (frames, sidecars, temps)
}

#[test]
fn a_batch_names_special_files_and_writes_each_frame_with_its_sidecar() {
    let dir = TempDir::new("special");
    let scene = scene_copy(&dir);
    // Entries with readings that are not frames: a FIFO, a folder, a dangling symlink, a loop.
    let fifo = scene.join("fifo.jpg");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    assert!(made.is_ok_and(|s| s.success()), "mkfifo");
    std::fs::create_dir_all(scene.join("folder.jpg")).expect("folder");
    std::os::unix::fs::symlink(scene.join("gone.jpg"), scene.join("dangling.jpg")).expect("link");
    std::os::unix::fs::symlink(scene.join("loop.jpg"), scene.join("loop.jpg")).expect("loop");
    // A frame in a format plumbline does not read, with a reading (it was dropped without a
    // word), and one without a reading (not part of the batch).
    std::fs::copy(scene.join("view01.jpg"), scene.join("bitmap.bmp")).expect("bmp");
    std::fs::copy(scene.join("view01.jpg"), scene.join("preview.gif")).expect("gif");
    // A frame whose reading turns the view off the canvas: its error names no file, the summary
    // names the frame.
    std::fs::copy(scene.join("view01.jpg"), scene.join("offcanvas.jpg")).expect("copy");
    let mut csv = std::fs::read_to_string(scene.join("readings.csv")).expect("csv");
    csv.push_str("offcanvas.jpg,45,45\n");
    for n in [
        "fifo.jpg",
        "folder.jpg",
        "dangling.jpg",
        "loop.jpg",
        "bitmap.bmp",
    ] {
        csv.push_str(&format!("{n},1.0,2.0\n"));
    }
    let csv_path = dir.write("readings.csv", &csv);
    let out_dir = dir.join("levelled");
    let start = std::time::Instant::now();
    let run = batch_cmd(&dir, &scene, &csv_path, &out_dir).run();
    assert!(
        start.elapsed().as_secs_f64() < 30.0,
        "the FIFO must not block"
    );
    assert_eq!(
        run.status.code(),
        Some(1),
        "failed frames make the exit non-zero"
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    for (n, why) in [
        ("fifo.jpg", "FIFO"),
        ("folder.jpg", "folder"),
        ("dangling.jpg", "cannot be opened"),
        ("loop.jpg", "cannot be opened"),
        ("bitmap.bmp", "a format plumbline does not read"),
        ("frame offcanvas.jpg", "off the canvas"),
    ] {
        assert!(
            stderr.lines().any(|l| l.contains(n) && l.contains(why)),
            "{n} not named with {why:?}: {stderr}"
        );
    }
    assert!(stderr.contains("6 of 18 frame(s) failed"), "{stderr}");
    // A reading whose frame is not there, or is hidden (no frame), is mentioned, not dropped
    // (the scene's readings name its held-out view too).
    assert!(
        stderr.contains("note: 1 reading(s) name no frame of") && stderr.contains(": heldout.jpg"),
        "{stderr}"
    );
    csv_extra(
        &csv_path,
        "missing.jpg,1.0,2.0\n.hidden.jpg,1.0,2.0\nnotes.txt,1.0,2.0\n",
    );
    std::fs::copy(scene.join("view01.jpg"), scene.join(".hidden.jpg")).expect("hidden");
    std::fs::write(scene.join("notes.txt"), "a frame's notes").expect("notes");
    let again = batch_cmd(&dir, &scene, &csv_path, &dir.join("again")).run();
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(
        stderr.contains("note: 4 reading(s) name no frame of")
            && stderr.contains("missing.jpg, .hidden.jpg (a hidden name: not a frame)")
            && stderr.contains("notes.txt (not an image's name: a batch reads png, jpg"),
        "{stderr}"
    );
    assert!(!stderr.contains("preview.gif"), "{stderr}");
    let (frames, sidecars, temps) = batch_outputs(&out_dir);
    assert_eq!(frames.len(), 12, "{frames:?}");
    assert_eq!(
        frames, sidecars,
        "every frame has its sidecar and no sidecar is alone"
    );
    assert!(temps.is_empty(), "temporaries left: {temps:?}");
}

#[test]
fn a_timed_batch_gives_each_frame_its_own_time_whatever_else_the_folder_holds() {
    // Frames as `ffmpeg -i clip.mp4 frame%d.jpg` names them (unpadded), frame 3 a dangling link,
    // frame 7 a WebP (a format plumbline does not read: it was left out, and every later frame got
    // the time and reading of the one before it), macOS AppleDouble files beside them: frame n is
    // levelled at t = (n - 1) / fps, always.
    let dir = TempDir::new("timed");
    let scene = scene_copy(&dir);
    let calib = r_ic_file(&dir);
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("dir");
    for i in 1..=12 {
        let f = frames.join(format!("frame{i}.jpg"));
        if i == 3 {
            std::os::unix::fs::symlink(dir.join("gone.jpg"), &f).expect("link");
        } else if i == 7 {
            let webp = frames.join("frame7.webp");
            std::fs::copy(scene.join("view07.jpg"), webp).expect("copy");
        } else if i == 9 || i == 11 {
            // JPEG's other names (Windows saves `.jfif`): left out, they shifted later frames too.
            let ext = if i == 9 { "jfif" } else { "JPE" };
            let other = frames.join(format!("frame{i}.{ext}"));
            std::fs::copy(scene.join(format!("view{i:02}.jpg")), other).expect("copy");
        } else {
            std::fs::copy(scene.join(format!("view{i:02}.jpg")), &f).expect("copy");
        }
    }
    for junk in ["._frame1.jpg", "._frame2.jpg"] {
        std::fs::write(frames.join(junk), [0u8, 5, 22, 7]).expect("junk");
    }
    let rows = std::fs::read_to_string(scene.join("readings.csv")).expect("csv");
    let mut timed = String::from("t,theta,phi\n");
    for (i, row) in rows.lines().skip(1).take(12).enumerate() {
        let (_, angles) = row.split_once(',').expect("row");
        timed.push_str(&format!("{:.1},{angles}\n", i as f64 / 5.0));
    }
    let csv = dir.write("timed.csv", &timed);
    let report = dir.join("report.jsonl");
    let timed_batch = |csv: &Path, fps: &str, out: &str| {
        plumbline(dir.path())
            .arg("correct")
            .flag("--backend", "cpu")
            .flag("--camera", scene.join("camera.json"))
            .flag("--calib", &calib)
            .flag("--readings", csv)
            .flag("--fps", fps)
            .io(&frames, dir.join(out))
    };
    // A rate as ffmpeg writes it (N/D, as 30000/1001) is a rate.
    let run = timed_batch(&csv, "10/2", "out")
        .flag("--report", &report)
        .run();
    assert_eq!(run.status.code(), Some(1), "frames 3 and 7 failed");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("frame3.jpg") && !stderr.contains("._frame"),
        "{stderr}"
    );
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("frame7.webp") && l.contains("a format plumbline does not read")),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&report).expect("report");
    let mut seen = Vec::new();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("json line");
        let name = v["frame"].as_str().expect("frame").to_string();
        let n: f64 = name
            .trim_start_matches("frame")
            .trim_end_matches(".jpg")
            .trim_end_matches(".jfif")
            .trim_end_matches(".JPE")
            .parse()
            .expect("number");
        let t = v["t"].as_f64().expect("t");
        assert!(
            (t - (n - 1.0) / 5.0).abs() < 1e-9,
            "{name} levelled at t = {t}"
        );
        seen.push(n as u32);
    }
    assert_eq!(seen, [1, 2, 4, 5, 6, 8, 9, 10, 11, 12], "natural order");
    // Two names for one place in time (`frame1.jpg` and `frame01.jpg`, or a case apart): which
    // comes first is a guess, refused before any frame is written.
    for twin in ["frame01.jpg", "FRAME2.JPG"] {
        std::fs::copy(scene.join("view01.jpg"), frames.join(twin)).expect("copy");
        timed_batch(&csv, "5", "out-twin").fails(&[twin, "--fps", "rename one"]);
        assert!(!dir.join("out-twin").exists(), "nothing written");
        std::fs::remove_file(frames.join(twin)).expect("remove");
    }
    // Frames past the readings' span, levelled from their own vertical (`--fallback vp`), keep
    // their place's time in the report.
    let short: String = timed.lines().take(11).map(|l| format!("{l}\n")).collect();
    let short = dir.write("short.csv", &short);
    let report = dir.join("report-vp.jsonl");
    let run = timed_batch(&short, "5", "out-vp")
        .flag("--fallback", "vp")
        .flag("--report", &report)
        .run();
    assert_eq!(run.status.code(), Some(1), "frames 3 and 7 failed");
    let text = std::fs::read_to_string(&report).expect("report");
    let vp: Vec<(String, f64)> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("json"))
        .filter(|v| v["source"] == "vp")
        .map(|v| {
            (
                v["frame"].as_str().expect("frame").to_string(),
                v["t"].as_f64().expect("t"),
            )
        })
        .collect();
    assert_eq!(
        vp,
        [
            ("frame11.JPE".to_string(), 2.0),
            ("frame12.jpg".to_string(), 2.2)
        ],
        "{text}"
    );
}

#[test]
fn a_stopped_batch_leaves_no_temporaries_and_stale_ones_are_swept() {
    let dir = TempDir::new("signal");
    let scene = scene_copy(&dir);
    let calib = r_ic_file(&dir);
    // A larger batch: the twelve views ten times over, so that SIGTERM arrives mid-run.
    let big = dir.join("big");
    std::fs::create_dir_all(&big).expect("big");
    let mut csv = String::from("image,theta,phi\n");
    for k in 0..10 {
        for v in 1..=12 {
            let name = format!("f{k}_{v:02}.jpg");
            std::fs::copy(scene.join(format!("view{v:02}.jpg")), big.join(&name)).expect("copy");
            csv.push_str(&format!("{name},{},{}\n", 0.5 * v as f64, -0.3 * k as f64));
        }
    }
    let csv_path = dir.write("readings.csv", &csv);
    let out_dir = dir.join("levelled");
    std::fs::create_dir_all(&out_dir).expect("out");
    let stale = out_dir.join(format!(".f0_01.jpg{TEMP_MARKER}999999999-3.tmp"));
    std::fs::write(&stale, b"left by a killed run").expect("stale");
    let mut child = plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", scene.join("camera.json"))
        .flag("--calib", &calib)
        .flag("--readings", &csv_path)
        .io(&big, &out_dir)
        .command()
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    // Wait until it has written a few frames, then stop it.
    let t0 = std::time::Instant::now();
    while batch_outputs(&out_dir).0.len() < 3 && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let killed = std::process::Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    assert!(killed.is_ok_and(|s| s.success()), "kill -TERM");
    let t1 = std::time::Instant::now();
    let status = child.wait().expect("wait");
    assert!(t1.elapsed().as_secs_f64() < SIGNAL_EXIT_S, "slow to stop");
    assert_eq!(
        status.code(),
        Some(128 + 15),
        "exit status after SIGTERM: {status:?}"
    );
    let (frames, sidecars, temps) = batch_outputs(&out_dir);
    assert!(frames.len() < 120, "stopped before the end");
    assert_eq!(frames, sidecars, "every frame written has its sidecar");
    assert!(temps.is_empty(), "temporaries left: {temps:?}");
}

#[test]
fn a_fifo_given_as_a_text_input_is_refused_at_once() {
    let dir = TempDir::new("fifo-text");
    let fifo = dir.join("camera.json");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    assert!(made.is_ok_and(|s| s.success()), "mkfifo");
    let scene = assets();
    let start = std::time::Instant::now();
    Cmd::detect(dir.path(), &fifo, [scene.join("view01.jpg")])
        .flag("--output", dir.join("obs.json"))
        .fails(&["camera.json", "not a regular file"]);
    assert!(
        start.elapsed().as_secs_f64() < 1.0,
        "took {:?}",
        start.elapsed()
    );
}

#[test]
fn the_frame_budget_and_the_camera_size_are_checked_from_the_header() {
    let dir = TempDir::new("budget");
    let scene = assets();
    let h = dir.write("h.json", r#"{"H": [[1,0,0],[0,1,0],[0,0,1]]}"#);
    Cmd::warp(dir.path(), "cpu", &h)
        .io(scene.join("view01.jpg"), dir.join("w.png"))
        .flag("--max-megapixels", "0.5")
        .fails(&["view01.jpg", "1024x768", "over the 0.5 MP budget"]);
    Cmd::warp(dir.path(), "cpu", &h)
        .io(scene.join("view01.jpg"), dir.join("w.png"))
        .flag("--max-megapixels", "nan")
        .fails(&["--max-megapixels", "got NaN"]);
    assert!(!dir.join("w.png").exists());
    // A frame of another size than the camera's is refused naming the frame, before decoding.
    let small = dir.join("small.png");
    plumbline::image::write_image(
        &plumbline::image::Image::new(64, 48, plumbline::image::PixelFormat::Gray8),
        &small,
    )
    .expect("small");
    let calib = r_ic_file(&dir);
    Cmd::correct(dir.path(), "cpu", scene.join("camera.json"), &calib, "1,2")
        .io(&small, dir.join("out.png"))
        .fails(&["small.png", "64x48", "1024x768"]);
}

/// Adds `rows` to the readings file at `path`.
fn csv_extra(path: &Path, rows: &str) {
    let mut text = std::fs::read_to_string(path).expect("csv");
    text.push_str(rows);
    std::fs::write(path, text).expect("csv");
}

/// `correct --readings` over `scene` into `out`, the CPU backend, with `extra` flags.
fn batch_cmd(dir: &TempDir, scene: &Path, csv: &Path, out: &Path) -> Cmd {
    plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", scene.join("camera.json"))
        .flag("--calib", r_ic_file(dir))
        .flag("--readings", csv)
        .io(scene, out)
}

#[test]
fn a_batch_report_or_sidecar_never_replaces_a_frame_and_a_resumed_report_goes_on() {
    let dir = TempDir::new("report");
    let scene = scene_copy(&dir);
    let csv = scene.join("readings.csv");
    let out = dir.join("out");
    // The report as a hard link to a frame of the input folder (outside it): refused before the
    // report is created, so the frame keeps its bytes.
    let link = dir.join("report.jsonl");
    std::fs::hard_link(scene.join("view02.jpg"), &link).expect("link");
    refused_unchanged(
        dir.path(),
        batch_cmd(&dir, &scene, &csv, &out).flag("--report", &link),
        &["--report", "would overwrite the input", "view02.jpg"],
    );
    std::fs::remove_file(&link).expect("unlink");
    // The report where the batch writes a frame or a sidecar, in an output folder that the batch
    // creates (the report replaced the frame, exit 0) and in one that exists.
    for name in ["view01.jpg", "view01.homography.json"] {
        refused_unchanged(
            dir.path(),
            batch_cmd(&dir, &scene, &csv, &out).flag("--report", out.join(name)),
            &["--report", "is where the batch writes", name],
        );
        assert!(!out.exists(), "{name}: the output folder was created");
    }
    // A report that cannot be written as a file, found before any frame is levelled (it failed
    // after the first frame was in place): in a folder that does not exist, or a folder itself.
    std::fs::create_dir_all(dir.join("a_folder")).expect("folder");
    for (report, why) in [
        (dir.join("no_such_folder/r.jsonl"), "does not exist"),
        (dir.join("a_folder"), "is a folder"),
    ] {
        refused_unchanged(
            dir.path(),
            batch_cmd(&dir, &scene, &csv, &out).flag("--report", &report),
            &["--report", why],
        );
        assert!(!out.exists(), "{why}: the output folder was created");
    }
    std::fs::create_dir_all(&out).expect("out");
    for name in ["view01.jpg", "view01.homography.json"] {
        refused_unchanged(
            dir.path(),
            batch_cmd(&dir, &scene, &csv, &out).flag("--report", out.join(name)),
            &["--report", "is where the batch writes", name],
        );
    }
    // Two frames of one stem would write one sidecar: refused before any work.
    let mut both = std::fs::read_to_string(&csv).expect("csv");
    std::fs::copy(scene.join("view03.jpg"), scene.join("view01.png")).expect("copy");
    both.push_str("view01.png,2.0,1.0\n");
    let both_csv = dir.write("both.csv", &both);
    refused_unchanged(
        dir.path(),
        batch_cmd(&dir, &scene, &both_csv, &out),
        &["view01.jpg and view01.png", "view01.homography.json"],
    );
    // ... and so where the second has no reading but --fallback vp levels it from its own vertical.
    refused_unchanged(
        dir.path(),
        batch_cmd(&dir, &scene, &csv, &out).flag("--fallback", "vp"),
        &["view01.jpg and view01.png", "view01.homography.json"],
    );
    std::fs::remove_file(scene.join("view01.png")).expect("rm");
    // A report inside the output folder under its own name is fine; resumed with --skip-existing,
    // it keeps the lines of the frames already done and adds the others'.
    let report = out.join("report.jsonl");
    let half: String = std::fs::read_to_string(&csv)
        .expect("csv")
        .lines()
        .take(7)
        .map(|l| format!("{l}\n"))
        .collect();
    let half_csv = dir.write("half.csv", &half);
    // (The six frames without a reading fail, as a stopped batch leaves them undone.)
    let first = batch_cmd(&dir, &scene, &half_csv, &out)
        .flag("--report", &report)
        .run();
    assert_eq!(first.status.code(), Some(1));
    let lines = |p: &Path| std::fs::read_to_string(p).expect("report").lines().count();
    assert_eq!(lines(&report), 6);
    batch_cmd(&dir, &scene, &csv, &out)
        .flag("--report", &report)
        .arg("--skip-existing")
        .ok();
    assert_eq!(
        lines(&report),
        12,
        "the resumed report holds every frame once"
    );
    // A frame redone (its output removed after the run) had its line twice, and the line a killed
    // run tore had the next one glued to it: the resumed report keeps each frame's last line
    // once, in name order, every line JSON.
    std::fs::remove_file(out.join("view03.jpg")).expect("rm");
    let mut torn = std::fs::read_to_string(&report).expect("report");
    torn.truncate(torn.len() - 40);
    std::fs::write(&report, &torn).expect("tear");
    std::fs::remove_file(out.join("view12.jpg")).expect("rm");
    batch_cmd(&dir, &scene, &csv, &out)
        .flag("--report", &report)
        .arg("--skip-existing")
        .ok();
    let text = std::fs::read_to_string(&report).expect("report");
    let frames: Vec<String> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("every line is JSON");
            v["frame"].as_str().expect("frame").to_string()
        })
        .collect();
    let want: Vec<String> = (1..=12).map(|i| format!("view{i:02}.jpg")).collect();
    assert_eq!(frames, want, "{text}");
}

#[test]
fn detect_refuses_two_images_of_one_name_or_overlay() {
    let dir = TempDir::new("names");
    let scene = scene_copy(&dir);
    for sub in ["a", "b"] {
        std::fs::create_dir_all(dir.join(sub)).expect("dir");
        std::fs::copy(scene.join("view01.jpg"), dir.join(sub).join("view01.jpg")).expect("copy");
    }
    std::fs::copy(scene.join("view02.jpg"), dir.join("a/view01.png")).expect("copy");
    let camera = scene.join("camera.json");
    let obs = dir.join("obs.json");
    refused_unchanged(
        dir.path(),
        Cmd::detect(
            dir.path(),
            &camera,
            [dir.join("a/view01.jpg"), dir.join("b/view01.jpg")],
        )
        .flag("--output", &obs),
        &["two images of one name", "view01.jpg"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::detect(
            dir.path(),
            &camera,
            [dir.join("a/view01.jpg"), dir.join("a/view01.png")],
        )
        .flag("--output", &obs)
        .flag("--overlay", dir.join("overlays")),
        &["both overlays would be view01.png"],
    );
    // An overlay is an output of its own: the observations file given as one image's overlay
    // (it was replaced by the overlay, exit 0), or an overlay's name a link to an input.
    let overlays = dir.join("ov");
    std::fs::create_dir_all(&overlays).expect("dir");
    refused_unchanged(
        dir.path(),
        Cmd::detect(dir.path(), &camera, [dir.join("a/view01.jpg")])
            .flag("--output", overlays.join("view01.png"))
            .flag("--overlay", &overlays),
        &["ov/view01.png", "is also given as the output"],
    );
    std::os::unix::fs::symlink(dir.join("a/view01.jpg"), overlays.join("view01.png"))
        .expect("link");
    refused_unchanged(
        dir.path(),
        Cmd::detect(dir.path(), &camera, [dir.join("a/view01.jpg")])
            .flag("--output", &obs)
            .flag("--overlay", &overlays),
        &["ov/view01.png", "would overwrite the input"],
    );
    std::fs::remove_file(overlays.join("view01.png")).expect("remove");
    // One photo under two names, through a link or as a copy: it would weigh twice in a fit.
    std::os::unix::fs::symlink(dir.join("a/view01.jpg"), dir.join("a/again.jpg")).expect("link");
    std::fs::copy(scene.join("view03.jpg"), dir.join("b/copy03.jpg")).expect("copy");
    refused_unchanged(
        dir.path(),
        Cmd::detect(
            dir.path(),
            &camera,
            [dir.join("a/view01.jpg"), dir.join("a/again.jpg")],
        )
        .flag("--output", &obs),
        &["one photo given twice", "through a link"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::calibrate_camera(
            dir.path(),
            "9x6",
            "0.025",
            dir.join("cam.json"),
            [scene.join("view03.jpg"), dir.join("b/copy03.jpg")],
        ),
        &["one photo given twice", "the same bytes"],
    );
    // The same picture in other bytes (data after its end, as some cameras append; a copy with
    // other metadata, or `jpegtran -progressive`, is the same): the same lines to the last bit.
    let mut bytes = std::fs::read(scene.join("view03.jpg")).expect("read");
    bytes.extend_from_slice(b"a camera's trailing notes");
    std::fs::write(dir.join("b/recoded03.jpg"), bytes).expect("write");
    refused_unchanged(
        dir.path(),
        Cmd::detect(
            dir.path(),
            &camera,
            [scene.join("view03.jpg"), dir.join("b/recoded03.jpg")],
        )
        .flag("--output", &obs),
        &["one photo given twice", "the same pixels"],
    );
    // ...and calibrate-camera alike: one board photo as a JPEG and as a PNG of its pixels.
    let board = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/chessboard");
    let left01 = plumbline::image::read_image(&board.join("left01.jpg")).expect("board");
    plumbline::image::write_image(&left01, &dir.join("b/left01.png")).expect("png");
    refused_unchanged(
        dir.path(),
        Cmd::calibrate_camera(
            dir.path(),
            "9x6",
            "0.025",
            dir.join("cam.json"),
            [
                board.join("left01.jpg"),
                board.join("left02.jpg"),
                dir.join("b/left01.png"),
                board.join("left03.jpg"),
            ],
        ),
        &["one photo given twice", "the same pixels", "left01.png"],
    );
    // Without overlays, one stem is fine.
    Cmd::detect(
        dir.path(),
        &camera,
        [dir.join("a/view01.jpg"), dir.join("a/view01.png")],
    )
    .flag("--output", &obs)
    .ok();
}

/// An output that cannot be written as what it is (a file output that is a folder or in a folder
/// that does not exist, a folder output that is a file) is refused before any work: found only
/// when written, it failed after the first output was in place (the levelled frame written, then
/// `--homography-out` a folder; `detect`'s observations written, then `--overlay` a file).
#[test]
fn outputs_of_the_wrong_kind_are_refused_before_anything_is_written() {
    let dir = TempDir::new("output_kinds");
    let scene = scene_copy(&dir);
    let cam = scene.join("camera.json");
    let csv = scene.join("readings.csv");
    let view = scene.join("view01.jpg");
    let calib = r_ic_file(&dir);
    let folder = dir.join("folder");
    std::fs::create_dir_all(&folder).expect("dir");
    let file = dir.write("file", "x");
    let single =
        || Cmd::correct(dir.path(), "cpu", &cam, &calib, "1,2").io(&view, dir.join("out.png"));
    refused_unchanged(
        dir.path(),
        single().flag("--homography-out", &folder),
        &["folder: is a folder", "give its file name"],
    );
    refused_unchanged(
        dir.path(),
        single().flag("--homography-out", dir.join("nowhere/h.json")),
        &["output folder", "nowhere", "does not exist"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::detect(dir.path(), &cam, [&view])
            .flag("--output", dir.join("obs.json"))
            .flag("--overlay", &file),
        &["file: is not a folder"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::on_images(dir.path(), "calibrate", &cam, [&scene], &csv)
            .flag("--output", dir.join("cal.json"))
            .flag("--observations-out", &folder),
        &["folder: is a folder"],
    );
    refused_unchanged(
        dir.path(),
        Cmd::warp(
            dir.path(),
            "cpu",
            dir.write("h.json", "[[1,0,0],[0,1,0],[0,0,1]]"),
        )
        .io(&view, &folder),
        &["folder: is a folder"],
    );
    refused_unchanged(
        dir.path(),
        batch_cmd(&dir, &scene, &csv, &file),
        &["file: is not a folder"],
    );
}
