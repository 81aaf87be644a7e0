//! Streams (issue 14): the corrector's stream API on owned frames, the pipelined batch against
//! frame-by-frame correction, the per-frame report, a killed batch resumed with `--skip-existing`,
//! and video through `ffmpeg`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Matrix3;
use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::geometry::{Camera, Reading};
use plumbline::image::{read_image, write_image, Image, PixelFormat};
use plumbline::io;
use plumbline::render::StripeWall;
use plumbline::synth;
use plumbline::BackendChoice;

use crate::correct_cli::{camera, write_calibration};
use crate::util::{plumbline, Cmd, TempDir};

fn reading(i: usize) -> Reading {
    Reading::new(1.0 + 0.25 * i as f64, -2.0 + 0.1 * i as f64).expect("reading")
}

fn frame(i: usize, format: PixelFormat) -> Image {
    StripeWall::default()
        .render(
            &camera(),
            &synth::system1_r_ic(),
            &reading(i),
            format,
            i as u64,
        )
        .expect("render")
}

/// Frames live at once while a stream runs (counted by a wrapper's drop).
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

struct Counted(Image);

impl Counted {
    fn new(img: Image) -> Self {
        let n = LIVE.fetch_add(1, Ordering::SeqCst) + 1;
        PEAK.fetch_max(n, Ordering::SeqCst);
        Counted(img)
    }
}

impl Drop for Counted {
    fn drop(&mut self) {
        LIVE.fetch_sub(1, Ordering::SeqCst);
    }
}

impl std::borrow::Borrow<Image> for Counted {
    fn borrow(&self) -> &Image {
        &self.0
    }
}

#[test]
fn the_stream_api_pulls_owned_frames_and_hands_each_result_out_in_order() {
    let template = frame(0, PixelFormat::Rgb8);
    for backend in [BackendChoice::Cpu, BackendChoice::Gpu] {
        let options = CorrectorOptions {
            backend,
            ..CorrectorOptions::default()
        };
        let Ok(mut c) = Corrector::new(camera(), synth::system1_r_ic(), options) else {
            assert!(
                std::env::var_os("PLUMBLINE_REQUIRE_GPU").is_none()
                    || backend == BackendChoice::Cpu,
                "no GPU"
            );
            continue;
        };
        LIVE.store(0, Ordering::SeqCst);
        PEAK.store(0, Ordering::SeqCst);
        // An "endless" camera: frames made on demand, 12 of them here.
        let frames = (0..12).map(|i| (Counted::new(template.clone()), reading(i)));
        let mut got: Vec<(usize, Image, Matrix3<f64>)> = Vec::new();
        c.correct_stream(frames, |i, input, levelled, h| {
            // Results come out while frames are still being pulled: at most two are held.
            assert!(
                LIVE.load(Ordering::SeqCst) <= 2,
                "frames held: {}",
                LIVE.load(Ordering::SeqCst)
            );
            drop(input);
            got.push((i, levelled.clone(), *h));
            Ok(())
        })
        .expect("stream");
        assert_eq!(got.len(), 12);
        assert!(
            PEAK.load(Ordering::SeqCst) <= 2,
            "peak {}",
            PEAK.load(Ordering::SeqCst)
        );
        for (i, img, h) in &got {
            let (single, hs) = c.correct(&template, &reading(*i)).expect("single");
            assert_eq!(h, &hs, "frame {i}");
            assert_eq!(img, &single, "frame {i} ({backend:?})");
        }
        // A reading that cannot level its frame ends the stream with its error, after the frames
        // before it came out.
        let bad = Reading {
            theta_deg: 89.9,
            phi_deg: 89.9,
        };
        let mut n = 0;
        let frames = (0..4).map(|i| (&template, if i == 2 { bad } else { reading(i) }));
        let e = c.correct_stream(frames, |_, _, _, _| {
            n += 1;
            Ok(())
        });
        assert!(e.is_err() && n == 2, "{e:?} after {n} frames");
    }
}

/// A folder of `n` rendered frames with a readings CSV, a camera and a calibration.
fn batch_inputs(dir: &TempDir, n: usize, ext: &str) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("mkdir");
    let mut csv = String::from("image,theta,phi\n");
    let img = frame(0, PixelFormat::Rgb8);
    for i in 0..n {
        let name = format!("f{i:03}.{ext}");
        write_image(&img, &frames.join(&name)).expect("write");
        let r = reading(i);
        csv.push_str(&format!("{name},{},{}\n", r.theta_deg, r.phi_deg));
    }
    let cam = dir.join("camera.json");
    io::write_camera(&cam, &camera()).expect("camera");
    (
        frames,
        dir.write("readings.csv", &csv),
        cam,
        write_calibration(dir, &synth::system1_r_ic()),
    )
}

fn batch(dir: &TempDir, cam: &Path, calib: &Path, csv: &Path, input: &Path, out: &str) -> Cmd {
    plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", cam)
        .flag("--calib", calib)
        .flag("--readings", csv)
        .io(input, out)
}

#[test]
fn the_pipelined_batch_equals_frame_by_frame_correct_and_reports_each_frame() {
    let dir = TempDir::new("pipelined");
    let n = 7;
    let (frames, csv, cam, calib) = batch_inputs(&dir, n, "png");
    batch(&dir, &cam, &calib, &csv, &frames, "out")
        .flag("--report", "report.jsonl")
        .ok();
    let report = std::fs::read_to_string(dir.join("report.jsonl")).expect("report");
    let lines: Vec<serde_json::Value> = report
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON object a line"))
        .collect();
    assert_eq!(lines.len(), n);
    for (i, l) in lines.iter().enumerate() {
        let name = format!("f{i:03}.png");
        assert_eq!(l["frame"], serde_json::json!(name), "in order");
        assert_eq!(l["source"], "reading");
        assert!(l["t"].is_null() && l["drift_deg"].is_null());
        assert!((l["theta_deg"].as_f64().expect("theta") - reading(i).theta_deg).abs() < 1e-12);
        let vf = l["valid_fraction"].as_f64().expect("valid_fraction");
        assert!(vf > 0.5 && vf <= 1.0, "{vf}");
        assert!(l["ms"].as_f64().expect("ms") > 0.0);
        // H as the sidecar has it, and the frame as `correct --tilt` writes it.
        let sidecar =
            io::read_homography(&dir.join("out").join(format!("f{i:03}.homography.json")))
                .expect("sidecar");
        for r in 0..3 {
            for c in 0..3 {
                assert_eq!(l["H"][r][c].as_f64(), Some(sidecar[(r, c)]));
            }
        }
        let single = dir.join(&format!("single{i}.png"));
        Cmd::correct(
            dir.path(),
            "cpu",
            &cam,
            &calib,
            &format!("{},{}", reading(i).theta_deg, reading(i).phi_deg),
        )
        .io(frames.join(&name), &single)
        .ok();
        let a = read_image(&single).expect("single");
        let b = read_image(&dir.join("out").join(&name)).expect("batch");
        assert_eq!(a, b, "frame {i}");
    }
}

#[test]
fn a_killed_batch_leaves_whole_outputs_and_skip_existing_completes_it() {
    let dir = TempDir::new("killed");
    let n = 40;
    let (frames, csv, cam, calib) = batch_inputs(&dir, n, "png");
    let out = dir.join("out");
    let mut child = batch(&dir, &cam, &calib, &csv, &frames, "out")
        .command()
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    // Kill it once a few frames are out, before the end.
    let start = std::time::Instant::now();
    loop {
        let done = std::fs::read_dir(&out)
            .map(|d| {
                d.filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "png"))
                })
                .count()
            })
            .unwrap_or(0);
        if done >= 4 || start.elapsed().as_secs() > 60 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().expect("kill -9");
    let _ = child.wait();
    let names = |suffix: &str| -> Vec<String> {
        std::fs::read_dir(&out)
            .expect("out")
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(suffix))
            .collect()
    };
    let done = names(".png");
    assert!(
        !done.is_empty() && done.len() < n,
        "killed after {} of {n} frames: not in the middle",
        done.len()
    );
    // Every output present decodes whole, with its sidecar beside it.
    for name in &done {
        let img = read_image(&out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((img.width, img.height), (640, 480));
    }
    // Resume: the rest is written, the finished ones are left and counted, temporaries removed.
    let whole = done
        .iter()
        .filter(|n| out.join(n.replace(".png", ".homography.json")).is_file())
        .count();
    let o = batch(&dir, &cam, &calib, &csv, &frames, "out")
        .arg("--skip-existing")
        .ok();
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        said.contains(&format!("{} skipped", whole))
            && said.contains(&format!("corrected {} frame", n - whole)),
        "{said}"
    );
    assert_eq!(names(".png").len(), n);
    assert!(
        names(".tmp").is_empty(),
        "temporaries left: {:?}",
        names(".tmp")
    );
    // Another writer's damage is levelled again, not skipped as done: an output cut short, one
    // emptied, a sidecar that does not read.
    let mut sorted = names(".png");
    sorted.sort();
    let bytes = std::fs::read(out.join(&sorted[0])).expect("output");
    std::fs::write(out.join(&sorted[0]), &bytes[..bytes.len() / 2]).expect("cut");
    std::fs::write(out.join(&sorted[1]), b"").expect("empty");
    std::fs::write(
        out.join(sorted[2].replace(".png", ".homography.json")),
        "{\"H\": [[1, 0]]}",
    )
    .expect("sidecar");
    // Nor is the input under the output's name, through a link, a hard link or as a copy: counted
    // done, it left the unlevelled frame as the levelled one.
    std::fs::remove_file(out.join(&sorted[3])).expect("remove");
    std::os::unix::fs::symlink(frames.join(&sorted[3]), out.join(&sorted[3])).expect("link");
    std::fs::remove_file(out.join(&sorted[4])).expect("remove");
    std::fs::hard_link(frames.join(&sorted[4]), out.join(&sorted[4])).expect("hard link");
    std::fs::copy(frames.join(&sorted[5]), out.join(&sorted[5])).expect("copy");
    // A report asked for only now lists the 6 frames redone, and says the others have no line.
    let o = batch(&dir, &cam, &calib, &csv, &frames, "out")
        .arg("--skip-existing")
        .flag("--report", dir.join("late.jsonl"))
        .ok();
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        said.contains("corrected 6 frame") && said.contains(&format!("{} skipped", n - 6)),
        "{said}"
    );
    let noted = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        noted.contains(&format!(
            "{} frame(s) skipped as already done have no line",
            n - 6
        )),
        "{noted}"
    );
    let lines = std::fs::read_to_string(dir.join("late.jsonl")).expect("report");
    assert_eq!(lines.lines().count(), 6, "{lines}");
    for name in &sorted[..6] {
        let img = read_image(&out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((img.width, img.height), (640, 480));
        let kind = std::fs::symlink_metadata(out.join(name))
            .expect("output")
            .file_type();
        assert!(kind.is_file(), "{name}: a file of its own");
        assert_ne!(
            std::fs::read(out.join(name)).expect("output"),
            std::fs::read(frames.join(name)).expect("input"),
            "{name}: levelled"
        );
        let sidecar = out.join(name.replace(".png", ".homography.json"));
        io::read_homography(&sidecar).expect("sidecar rewritten");
    }
}

/// Pipes raw RGB8 frames to `ffmpeg`, which writes `path` (H.264, nearly lossless) at `fps`.
fn make_video(path: &Path, frames: &[Image], fps: u32) {
    use std::io::Write;
    let (w, h) = (frames[0].width, frames[0].height);
    let mut child = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
        .args(["-s", &format!("{w}x{h}"), "-r", &fps.to_string(), "-i", "-"])
        .args([
            "-c:v",
            "libx264",
            "-preset",
            "ultrafast",
            "-crf",
            "4",
            "-pix_fmt",
            "yuv444p",
        ])
        .arg(path)
        .stdin(std::process::Stdio::piped())
        .spawn()
        .expect("ffmpeg (the test command installs it)");
    let mut stdin = child.stdin.take().expect("stdin");
    for f in frames {
        stdin.write_all(&f.data).expect("frame to ffmpeg");
    }
    drop(stdin);
    assert!(
        child.wait().expect("ffmpeg").success(),
        "ffmpeg made no video"
    );
}

/// Runs `ffmpeg -v error -y BEFORE -i INPUT AFTER OUTPUT` (the options split at spaces; the test
/// command installs `ffmpeg`), asserting it succeeded.
fn ffmpeg(before: &str, input: &Path, after: &str, output: &Path) {
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-nostdin"])
        .args(before.split_whitespace())
        .arg("-i")
        .arg(input)
        .args(after.split_whitespace())
        .arg(output)
        .output()
        .expect("ffmpeg (the test command installs it)");
    assert!(
        out.status.success(),
        "ffmpeg {before} -i {} {after} {}: {}",
        input.display(),
        output.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `plumbline correct --backend cpu` of videos taken with a camera, levelled with the System 1
/// calibration and timed readings (their files written into the test's folder).
struct VideoJob {
    dir: PathBuf,
    camera: PathBuf,
    calib: PathBuf,
    readings: PathBuf,
}

impl VideoJob {
    fn new(dir: &TempDir, cam: &Camera, csv: &str) -> Self {
        let camera = dir.join(&format!("camera_{}x{}.json", cam.width, cam.height));
        io::write_camera(&camera, cam).expect("camera");
        VideoJob {
            dir: dir.path().to_path_buf(),
            camera,
            calib: write_calibration(dir, &synth::system1_r_ic()),
            readings: dir.write("t.csv", csv),
        }
    }

    /// The command levelling `input` into `output` (in the folder).
    fn cmd(&self, input: &Path, output: &str) -> Cmd {
        plumbline(&self.dir)
            .arg("correct")
            .flag("--backend", "cpu")
            .flag("--camera", &self.camera)
            .flag("--calib", &self.calib)
            .flag("--readings", &self.readings)
            .io(input, output)
    }
}

/// The two rendered frames and the video `name` of them in `dir` (5 fps), as most video tests start.
fn two_frame_video(dir: &TempDir, name: &str) -> (Vec<Image>, PathBuf) {
    let frames: Vec<Image> = (0..2).map(|i| frame(i, PixelFormat::Rgb8)).collect();
    let path = dir.join(name);
    make_video(&path, &frames, 5);
    (frames, path)
}

/// Frames of the corrected video, decoded.
fn video_frames(path: &Path) -> Vec<Image> {
    let mut r = plumbline::video::VideoReader::open(path).expect("open the output");
    let mut out = Vec::new();
    while let Some(f) = r.next_frame().expect("decode") {
        out.push(f);
    }
    out
}

/// Largest |dx| / length of the stripe edges of a levelled frame, measured as `correct_cli` does.
fn edge_tilt(img: &Image, cam: &Camera, h: &Matrix3<f64>, reading: &Reading) -> (f64, usize) {
    let wall = StripeWall::default();
    let (y1, y2) = (600u32, 2400u32);
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for x_g in wall.edge_positions(40) {
        let Some(raw) = wall
            .project(cam, &synth::system1_r_ic(), reading, x_g, 0.0)
            .ok()
            .flatten()
        else {
            continue;
        };
        if !cam.contains(&raw, 0.0) {
            continue;
        }
        let u = cam.undistort_pixel(&raw);
        let q = h * nalgebra::Vector3::new(u.x, u.y, 1.0);
        let x = q.x / q.z;
        if !(200.0..3890.0).contains(&x) {
            continue;
        }
        let (lo, hi) = ((x - 3.5) as u32, (x + 3.5) as u32);
        let (Some(a), Some(b)) = (
            crate::correct_cli::band_centroid(img, y1, lo, hi),
            crate::correct_cli::band_centroid(img, y2, lo, hi),
        ) else {
            continue;
        };
        worst = worst.max((a - b).abs() / (y2 - y1) as f64);
        n += 1;
    }
    (worst, n)
}

/// Plumb lines of a levelled 12 MP video frame after the output codec (H.264 at ffmpeg's default
/// quality): |dx| / length at most this, as for stills (measured: 4e-5 to 1e-4).
const VIDEO_VERTICAL_TOLERANCE: f64 = 1e-3;

#[test]
fn a_12_megapixel_video_with_timed_readings_is_levelled_frame_for_frame() {
    let dir = TempDir::new("video");
    let cam = synth::system1_camera(true);
    let wall = StripeWall {
        supersample: 1,
        ..StripeWall::default()
    };
    // Readings at t = 0 and 0.4 s; frames at 5 fps: 0, 0.2 (interpolated), 0.4.
    let csv_text = "t,theta,phi\n0,2.5,-1.5\n0.4,3.5,-0.5\n";
    let csv = dir.write("t.csv", csv_text);
    let timed = match io::read_readings_file(&csv, &io::ReadingsOptions::default()).expect("csv") {
        io::Readings::ByTime(t) => t,
        io::Readings::ByImage(_) => panic!("timed"),
    };
    let truth: Vec<Reading> = [0.0, 0.2, 0.4]
        .iter()
        .map(|&t| timed.at(t).expect("reading").0)
        .collect();
    let frames: Vec<Image> = truth
        .iter()
        .enumerate()
        .map(|(i, r)| {
            wall.render(&cam, &synth::system1_r_ic(), r, PixelFormat::Rgb8, i as u64)
                .expect("render")
        })
        .collect();
    let input = dir.join("in.mp4");
    make_video(&input, &frames, 5);
    let o = VideoJob::new(&dir, &cam, csv_text)
        .cmd(&input, "out.mp4")
        .flag("--report", "r.jsonl")
        .ok();
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(said.contains("corrected 3 frame(s)"), "{said}");
    // Frame rate and size kept, every frame present.
    let info = plumbline::video::probe(&dir.join("out.mp4")).expect("probe");
    assert_eq!(
        (info.width, info.height, info.rate.as_str()),
        (4090, 3072, "5/1")
    );
    let out = video_frames(&dir.join("out.mp4"));
    assert_eq!(out.len(), 3);
    let report: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("r.jsonl"))
        .expect("report")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    let sources: Vec<&str> = report
        .iter()
        .map(|l| l["source"].as_str().expect("source"))
        .collect();
    assert_eq!(sources, ["reading", "interpolated", "reading"]);
    for (i, l) in report.iter().enumerate() {
        assert_eq!(l["frame"], serde_json::json!(i));
        assert!((l["t"].as_f64().expect("t") - 0.2 * i as f64).abs() < 1e-12);
        let h = Matrix3::from_fn(|r, c| l["H"][r][c].as_f64().expect("H"));
        let (tilt, edges) = edge_tilt(&out[i], &cam, &h, &truth[i]);
        eprintln!("frame {i}: {edges} edges, worst |dx|/length {tilt:.2e}");
        assert!(edges >= 10, "frame {i}: only {edges} edges measured");
        assert!(tilt <= VIDEO_VERTICAL_TOLERANCE, "frame {i}: {tilt}");
    }
    // A frame beyond the readings' span is named, and nothing is written: neither the video nor
    // its report, and the earlier report is left as it was.
    let before = std::fs::read(dir.join("r.jsonl")).expect("report");
    VideoJob::new(&dir, &cam, "t,theta,phi\n0,2.5,-1.5\n0.3,3.5,-0.5\n")
        .cmd(&input, "out2.mp4")
        .flag("--report", "r2.jsonl")
        .fails(&["t = 0.400 s", "outside"]);
    assert!(!dir.join("out2.mp4").exists());
    assert!(!dir.join("r2.jsonl").exists(), "a report of no video");
    // A refused run (flags a video cannot take, readings by image) leaves the report alone.
    for (flag, value, needle) in [
        ("--skip-existing", None, "nothing to resume"),
        ("--fps", Some("25"), "their own times"),
        ("--strip-metadata", None, "still outputs"),
    ] {
        let cmd = VideoJob::new(&dir, &cam, csv_text)
            .cmd(&input, "out.mp4")
            .flag("--report", "r.jsonl");
        let cmd = match value {
            Some(v) => cmd.flag(flag, v),
            None => cmd.arg(flag),
        };
        cmd.fails(&[flag, needle]);
    }
    VideoJob::new(&dir, &cam, "image,theta,phi\nx.jpg,1,2\n")
        .cmd(&input, "out.mp4")
        .flag("--report", "r.jsonl")
        .fails(&["matched by time"]);
    assert_eq!(std::fs::read(dir.join("r.jsonl")).expect("report"), before);
}

#[test]
fn video_without_ffmpeg_gives_one_clear_line() {
    let dir = TempDir::new("noffmpeg");
    let cam_path = dir.join("camera.json");
    io::write_camera(&cam_path, &camera()).expect("camera");
    let calib = write_calibration(&dir, &synth::system1_r_ic());
    let csv = dir.write("t.csv", "t,theta,phi\n0,2.5,-1.5\n");
    let input = dir.write("in.mp4", "not really a video");
    plumbline(dir.path())
        .arg("correct")
        .env("PATH", dir.path())
        .flag("--camera", &cam_path)
        .flag("--calib", &calib)
        .flag("--readings", &csv)
        .io(&input, "out.mp4")
        .fails(&["ffprobe", "ffmpeg"]);
}

/// Mean absolute difference of two frames' samples.
fn mean_abs_diff(a: &Image, b: &Image) -> f64 {
    assert_eq!((a.width, a.height, a.format), (b.width, b.height, b.format));
    let sum: u64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| x.abs_diff(y) as u64)
        .sum();
    sum as f64 / a.data.len() as f64
}

/// The levelled frames of a tagged video may differ from the untagged one's by the codec's noise
/// only (measured: 0, as the same frames are encoded the same way); a turned or scrambled frame
/// differs by tens of levels.
const SAME_FRAMES_MEAN_ABS: f64 = 0.5;

/// Phones tag portrait video with a display rotation, which `ffmpeg` applies when decoding unless
/// told not to: that gave 480x640 frames for a video probed as 640x480, read row by row into the
/// wrong shape. Frames are levelled as stored, and written upright without the tag (levelled
/// frames are upright as stored: a player turning them by the input's tag would show them on their
/// side); a camera file with the sides swapped is refused with the rotation named.
#[test]
fn a_video_with_a_display_rotation_is_levelled_as_stored_and_written_upright_without_it() {
    let dir = TempDir::new("rotated");
    let (_, plain) = two_frame_video(&dir, "plain.mp4");
    let turned = dir.join("turned.mp4");
    ffmpeg("", &plain, "-c copy -metadata:s:v:0 rotate=90", &turned);
    let info = plumbline::video::probe(&turned).expect("probe");
    assert_eq!(
        (info.width, info.height, info.rotation),
        (640, 480, 90),
        "this ffmpeg did not write the rotation as a display matrix"
    );
    assert_eq!(plumbline::video::probe(&plain).expect("probe").rotation, 0);
    // The decoder gives the stored frames: those of the untagged video.
    let stored = video_frames(&turned);
    let reference = video_frames(&plain);
    assert_eq!(stored.len(), 2);
    for (a, b) in stored.iter().zip(&reference) {
        assert!(mean_abs_diff(a, b) <= SAME_FRAMES_MEAN_ABS);
    }
    let csv = "t,theta,phi\n0,1,-2\n0.2,1.25,-1.9\n";
    let job = VideoJob::new(&dir, &camera(), csv);
    let level = |input: &Path, output: &str| {
        job.cmd(input, output).ok();
        dir.join(output)
    };
    let out_turned = level(&turned, "out_turned.mp4");
    let out_plain = level(&plain, "out_plain.mp4");
    let info = plumbline::video::probe(&out_turned).expect("probe");
    assert_eq!((info.width, info.height, info.rotation), (640, 480, 0));
    assert_eq!(
        plumbline::video::probe(&out_plain).expect("probe").rotation,
        0
    );
    let (a, b) = (video_frames(&out_turned), video_frames(&out_plain));
    assert_eq!(a.len(), 2);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        let d = mean_abs_diff(x, y);
        eprintln!("frame {i}: mean |difference| {d:.3}");
        assert!(d <= SAME_FRAMES_MEAN_ABS, "frame {i}: {d}");
    }
    // Only the finished outputs are left (the untagged encoding was a temporary).
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("mp4"))
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["out_plain.mp4", "out_turned.mp4", "plain.mp4", "turned.mp4"]
    );
    // A camera file of the displayed size is refused, naming the rotation.
    let swapped =
        Camera::new(480, 640, 560.0, 560.0, 236.0, 322.0, camera().distortion).expect("camera");
    VideoJob::new(&dir, &swapped, csv)
        .cmd(&turned, "refused.mp4")
        .fails(&["turned.mp4", "640x480", "turn them 90°", "-noautorotate"]);
    assert!(!dir.join("refused.mp4").exists());
    // Without a rotation to explain it, the stills' message alone.
    let said = VideoJob::new(&dir, &swapped, csv)
        .cmd(&plain, "refused.mp4")
        .fails(&["plain.mp4: its frames: is 640x480 but the camera file describes 480x640 images"]);
    assert!(!said.contains("turn them"), "{said}");
    assert!(!dir.join("refused.mp4").exists());
}

/// How long a video that should be refused at once may take (it takes well under a second; a run
/// that stalls on a full pipe never ends).
const REFUSAL_LIMIT: std::time::Duration = std::time::Duration::from_secs(60);

/// `correct --readings t.csv` of `input` into `output`, which must fail within [`REFUSAL_LIMIT`]
/// with one line holding every needle and leave no output.
fn refuses_video(
    dir: &TempDir,
    cam: &Camera,
    input: &Path,
    output: &str,
    needles: &[&str],
) -> String {
    let (out, _) = VideoJob::new(dir, cam, "t,theta,phi\n0,1,-2\n100,1.25,-1.9\n")
        .cmd(input, output)
        .run_within(REFUSAL_LIMIT);
    let line = crate::util::assert_clean_failure(&out, needles);
    assert!(!dir.join(output).exists(), "{output} was written");
    line
}

/// A video with bytes damaged through it: `ffmpeg` conceals the damaged frames and writes one error
/// line after another, more than a pipe holds. plumbline left them in the pipe while it waited for
/// frames, and both waited for ever; now it reads them as they come and refuses the video.
#[test]
fn a_damaged_video_is_refused_not_concealed_and_does_not_stall() {
    let dir = TempDir::new("damaged_video");
    // 40 s of small frames, bytes flipped through the middle of the stream (the index at its end
    // left whole).
    let sound = dir.join("sound.mp4");
    let options = "-frames:v 1200 -c:v libx264 -preset ultrafast -crf 4 -pix_fmt yuv444p";
    let source = Path::new("testsrc2=size=160x120:rate=30");
    ffmpeg("-f lavfi", source, options, &sound);
    let mut bytes = std::fs::read(&sound).expect("video");
    let n = bytes.len();
    for p in (n / 10..n * 7 / 10).step_by(2503) {
        bytes[p] ^= 0xA5;
    }
    let damaged = dir.join("damaged.mp4");
    std::fs::write(&damaged, &bytes).expect("write");
    // The damage makes ffmpeg write more than a pipe's 64 KiB of errors (so the stall is tested).
    let said = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(&damaged)
        .args(["-f", "null", "-"])
        .output()
        .expect("ffmpeg");
    assert!(
        said.stderr.len() > 64 << 10,
        "only {} bytes of errors",
        said.stderr.len()
    );
    let small =
        Camera::new(160, 120, 140.0, 140.0, 79.5, 59.5, camera().distortion).expect("camera");
    refuses_video(
        &dir,
        &small,
        &damaged,
        "out.mp4",
        &["damaged.mp4", "damaged at or after frame"],
    );
}

/// A FIFO named as a video is refused at once: `ffprobe` would wait on it for ever.
#[test]
fn a_fifo_given_as_a_video_is_refused_without_blocking() {
    let dir = TempDir::new("fifo_video");
    let fifo = dir.join("live.mp4");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo");
    assert!(made.success(), "mkfifo failed");
    refuses_video(
        &dir,
        &camera(),
        &fifo,
        "out.mp4",
        &["live.mp4", "not a regular file (a FIFO)"],
    );
    // An empty file (a recording that never started) is said to be empty, not to lack an index.
    let empty = dir.write("empty.mp4", "");
    refuses_video(
        &dir,
        &camera(),
        &empty,
        "out2.mp4",
        &["empty.mp4", "is empty (0 bytes)"],
    );
}

/// A transport stream cut off mid-frame (a recording that stopped, a partial copy): `ffmpeg`
/// decodes the last frame's half, conceals the rest and exits 0. That frame is refused.
#[test]
fn a_transport_stream_cut_off_mid_frame_is_refused() {
    let dir = TempDir::new("cut_video");
    let frames: Vec<Image> = (0..6).map(|i| frame(i, PixelFormat::Rgb8)).collect();
    let whole = dir.join("whole.ts");
    make_video(&whole, &frames, 5);
    assert_eq!(video_frames(&whole).len(), 6);
    let bytes = std::fs::read(&whole).expect("video");
    let cut = dir.join("cut.ts");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4 + 777]).expect("write");
    refuses_video(
        &dir,
        &camera(),
        &cut,
        "out.mp4",
        &["cut.ts", "damaged at or after frame", "h264"],
    );
}

/// A transport stream cut at a packet's boundary (where a recorder stopped): no layer checks that
/// and `ffmpeg` says nothing. The B-frames shown before the last P-frame that arrived never did,
/// and the constant rate filled their places with copies of the frames before them: levelled with
/// exit 0, two frames made of no picture. Refused from the times of its packets.
#[test]
fn a_transport_stream_cut_at_a_packet_boundary_is_refused() {
    let dir = TempDir::new("ts_boundary");
    let whole = dir.join("whole.ts");
    let source = Path::new("testsrc2=size=320x240:rate=10");
    let options = "-frames:v 60 -c:v libx264 -bf 3 -pix_fmt yuv420p";
    ffmpeg("-f lavfi", source, options, &whole);
    let bytes = std::fs::read(&whole).expect("video");
    // Cut where a video frame's packet starts (payload unit start, ffmpeg's video PID 0x100),
    // past the middle: every frame before the cut is whole.
    let starts_frame = |p: &[u8]| p[0] == 0x47 && p[1] & 0x40 != 0 && (p[1] & 0x1f, p[2]) == (1, 0);
    let at = (bytes.len() / 2 / 188..bytes.len() / 188)
        .find(|&k| starts_frame(&bytes[188 * k..]))
        .expect("a frame's first packet");
    let cut = dir.join("cut.ts");
    std::fs::write(&cut, &bytes[..188 * at]).expect("write");
    assert!(
        ffmpeg_says(&cut, "error").trim().is_empty(),
        "ffmpeg reports the cut itself"
    );
    let cam =
        Camera::new(320, 240, 280.0, 280.0, 159.5, 119.5, camera().distortion).expect("camera");
    refuses_video(
        &dir,
        &cam,
        &cut,
        "out.mp4",
        &["cut.ts", "is cut off", "never arrived"],
    );
    // The whole stream is levelled, every frame.
    let job = VideoJob::new(&dir, &cam, "t,theta,phi\n0,1,-2\n100,1.25,-1.9\n");
    job.cmd(&whole, "whole.mp4").ok();
    assert_eq!(video_frames(&dir.join("whole.mp4")).len(), 60);
    // A frame a variable-rate recording skipped near its end is no cut, with B-frames or without
    // (both were refused as cut off).
    for bf in [3, 0] {
        let skipped = dir.join(&format!("skipped{bf}.ts"));
        let options = format!(
            "-frames:v 59 -vf select=not(eq(n\\,52)) -vsync vfr -c:v libx264 -bf {bf} -pix_fmt yuv420p"
        );
        ffmpeg("-f lavfi", source, &options, &skipped);
        job.cmd(&skipped, &format!("skipped{bf}.mp4")).ok();
    }
}

/// `--max-megapixels` holds for a video's frames as for stills: it was ignored for a video.
#[test]
fn the_frame_budget_holds_for_a_video() {
    let dir = TempDir::new("video_budget");
    let (_, plain) = two_frame_video(&dir, "plain.mp4");
    let job = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n0.2,1.25,-1.9\n");
    job.cmd(&plain, "small.mp4")
        .flag("--max-megapixels", "0.2")
        .fails(&[
            "plain.mp4",
            "640x480 pixels (0.3072 MP), over the 0.2 MP budget",
        ]);
    assert!(!dir.join("small.mp4").exists());
    job.cmd(&plain, "ok.mp4")
        .flag("--max-megapixels", "0.31")
        .ok();
}

/// What `ffmpeg` writes decoding `path` at `level` (`error`, `level+warning`).
fn ffmpeg_says(path: &Path, level: &str) -> String {
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", level, "-nostdin", "-i"])
        .arg(path)
        .args(["-f", "null", "-"])
        .output()
        .expect("ffmpeg");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A transport stream with a run of bytes overwritten: `ffmpeg` says only, at warning level, that
/// the packets are corrupt, passes them on and exits 0, and at `-v error` (what plumbline decoded
/// at) it says nothing: the video was levelled with smeared frames, exit 0. Refused now.
#[test]
fn damage_ffmpeg_reports_only_as_a_warning_is_refused() {
    let dir = TempDir::new("warned_video");
    let whole = dir.join("whole.ts");
    let source = Path::new("testsrc2=size=320x240:rate=10");
    ffmpeg(
        "-f lavfi",
        source,
        "-frames:v 20 -c:v libx264 -pix_fmt yuv420p",
        &whole,
    );
    assert!(ffmpeg_says(&whole, "level+warning").is_empty());
    let cam =
        Camera::new(320, 240, 280.0, 280.0, 159.5, 119.5, camera().distortion).expect("camera");
    let bytes = std::fs::read(&whole).expect("video");
    // The first place whose damage ffmpeg names only as a warning (most are, in a transport
    // stream: the sync bytes and counters of its 188-byte packets are overwritten).
    let damaged = dir.join("damaged.ts");
    let found = (1..20).map(|k| bytes.len() * k / 20).find(|&at| {
        let mut b = bytes.clone();
        for (i, x) in b[at..at + 200].iter_mut().enumerate() {
            *x = [0xDE, 0xAD, 0xBE, 0xEF][i % 4];
        }
        std::fs::write(&damaged, &b).expect("write");
        ffmpeg_says(&damaged, "error").is_empty()
            && ffmpeg_says(&damaged, "level+warning").contains("corrupt")
    });
    assert!(
        found.is_some(),
        "no damage that ffmpeg names only as a warning"
    );
    refuses_video(
        &dir,
        &cam,
        &damaged,
        "out.mp4",
        &["damaged.ts", "damaged at or after frame", "corrupt"],
    );
    // Two sound streams joined byte for byte: ffmpeg flags the packet at the join (the frames
    // decode whole); refused with the way to join them cleanly.
    let mut joined = bytes.clone();
    joined.extend_from_slice(&bytes);
    let cat = dir.join("cat.ts");
    std::fs::write(&cat, &joined).expect("write");
    refuses_video(
        &dir,
        &cam,
        &cat,
        "cat_out.mp4",
        &["cat.ts", "corrupt", "-f concat"],
    );
    // The sound video (nothing said at warning level) is levelled.
    let (out, _) = VideoJob::new(&dir, &cam, "t,theta,phi\n0,1,-2\n100,1.25,-1.9\n")
        .cmd(&whole, "whole_out.mp4")
        .run_within(REFUSAL_LIMIT);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The codec's noise between a frame levelled by the library and the same frame after the
/// output's H.264 at ffmpeg's default quality (4:4:4; measured: about 0.4 levels).
const CODEC_MEAN_ABS: f64 = 1.5;

/// Frames with an odd side (a cropped or 4:4:4 source): `libx264` refuses MP4's usual 4:2:0 for
/// them, which failed the whole video after it started; such an MP4 or MOV is written in 4:4:4.
#[test]
fn a_video_of_odd_size_is_written_as_mp4_in_4_4_4() {
    let dir = TempDir::new("odd_video");
    let base = camera();
    let cam = Camera::new(641, 481, 560.0, 560.0, 322.0, 236.0, base.distortion).expect("camera");
    let readings = [
        Reading::new(1.0, -2.0).expect("reading"),
        Reading::new(1.0, -2.0).expect("reading"),
    ];
    let frames: Vec<Image> = readings
        .iter()
        .enumerate()
        .map(|(i, r)| {
            StripeWall::default()
                .render(&cam, &synth::system1_r_ic(), r, PixelFormat::Rgb8, i as u64)
                .expect("render")
        })
        .collect();
    let input = dir.join("odd.mkv");
    make_video(&input, &frames, 5);
    let job = VideoJob::new(&dir, &cam, "t,theta,phi\n0,1,-2\n1,1,-2\n");
    let decoded = video_frames(&input);
    let mut corrector = Corrector::new(
        cam,
        synth::system1_r_ic(),
        CorrectorOptions {
            backend: BackendChoice::Cpu,
            ..CorrectorOptions::default()
        },
    )
    .expect("corrector");
    for ext in ["mp4", "mov"] {
        let output = format!("out.{ext}");
        job.cmd(&input, &output).ok();
        let info = plumbline::video::probe(&dir.join(&output)).expect("probe");
        assert_eq!((info.width, info.height), (641, 481));
        assert_eq!(info.pix_fmt, "yuv444p");
        let out = video_frames(&dir.join(&output));
        assert_eq!(out.len(), 2);
        for (i, (got, src)) in out.iter().zip(&decoded).enumerate() {
            let (want, _) = corrector.correct(src, &readings[i]).expect("correct");
            let d = mean_abs_diff(got, &want);
            eprintln!("{output} frame {i}: mean |difference| {d:.3} from the library's");
            assert!(d <= CODEC_MEAN_ABS, "{output} frame {i}: {d}");
        }
    }
}

/// A batch's `--input` file is a video whatever its name (`ffprobe` decides): a camcorder's
/// `.MTS` is levelled; an audio file with a cover picture holds no video; an image is pointed to
/// `--tilt`; a video name plumbline does not write is refused before anything is decoded.
#[test]
fn a_batch_input_file_is_a_video_by_its_content() {
    let dir = TempDir::new("video_names");
    let (frames, mp4) = two_frame_video(&dir, "clip.mp4");
    let mts = dir.join("CLIP0001.MTS");
    ffmpeg("", &mp4, "-c copy -f mpegts", &mts);
    let job = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n1,1.25,-1.9\n");
    let correct = |input: &Path, output: &str| job.cmd(input, output);
    correct(&mts, "levelled.m2ts").ok();
    assert_eq!(video_frames(&dir.join("levelled.m2ts")).len(), 2);
    // A clip named with its time of day holds colons, which ffmpeg would read as a protocol.
    let timed = dir.join("2024-01-01T12:30:00.mp4");
    std::fs::copy(&mp4, &timed).expect("copy");
    correct(&timed, "12:30:00-levelled.mp4").ok();
    assert_eq!(video_frames(&dir.join("12:30:00-levelled.mp4")).len(), 2);
    // The same frames as the MP4 it was copied from gives.
    correct(&mp4, "levelled.ts").ok();
    for (a, b) in video_frames(&dir.join("levelled.m2ts"))
        .iter()
        .zip(&video_frames(&dir.join("levelled.ts")))
    {
        let d = mean_abs_diff(a, b);
        assert!(d <= CODEC_MEAN_ABS, "{d}");
    }
    // Sound with a cover picture: `ffprobe` sees a video stream, but it is a picture.
    let png = dir.join("cover.png");
    write_image(&frames[0], &png).expect("png");
    let m4a = dir.join("song.m4a");
    let cover = "-map 0 -map 1 -c:a aac -c:v png -disposition:v:0 attached_pic";
    ffmpeg("-f lavfi -i sine=d=1", &png, cover, &m4a);
    correct(&m4a, "out.mp4").fails(&["song.m4a", "no video stream", "cover picture"]);
    correct(&png, "out.mp4").fails(&["--input", "cover.png", "one image", "--tilt"]);
    // The content decides, not the name: a JPEG named .mp4 is one image, an MP4 named .jpg a video.
    let photo = dir.join("photo.mp4");
    write_image(&frames[0], &dir.join("photo.jpg")).expect("jpeg");
    std::fs::rename(dir.join("photo.jpg"), &photo).expect("rename");
    correct(&photo, "out.mp4").fails(&["photo.mp4", "one image", "--tilt"]);
    // A video given to --tilt is named as a video (it was "not a recognised image").
    plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", &job.camera)
        .flag("--calib", &job.calib)
        .flag("--tilt", "1,2")
        .io(&mp4, dir.join("one.png"))
        .fails(&["clip.mp4", "is a video", "`t` column"]);
    let misnamed = dir.join("clip.jpg");
    std::fs::copy(&mp4, &misnamed).expect("copy");
    correct(&misnamed, "misnamed.mp4").ok();
    assert_eq!(video_frames(&dir.join("misnamed.mp4")).len(), 2);
    correct(&mts, "out.3gp").fails(&["out.3gp", "not a video file name", "mp4"]);
    // MPEG-1 has eight frame rates, and 5 fps is none of them: refused before anything is decoded.
    correct(&mts, "out.mpg").fails(&["out.mpg", "MPEG-1", "no frame rate of 5/1"]);
    correct(&dir.join("absent.mp4"), "out.mp4").fails(&["--input", "absent.mp4"]);
    for gone in ["out.mp4", "out.3gp", "out.mpg"] {
        assert!(!dir.join(gone).exists());
    }
}

/// `ffprobe`'s `entries` of `path`'s first video stream, comma-separated.
fn probe_video(path: &Path, entries: &str) -> String {
    let out = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .arg(format!("stream={entries}"))
        .args(["-of", "csv=p=0"])
        .arg(path)
        .output()
        .expect("ffprobe");
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// Containers are written in what players decode: Matroska as H.264 4:2:0 with the input's colour
/// matrix and tags (it took 4:4:4 converted with BT.601, untagged: an HD BT.709 input's greens off
/// by 25 levels), WebM as VP9 profile 0 (it took 4:4:4 RGB, profile 1, which few browsers play), a
/// `.m2ts` with BDAV's 192-byte packets (it got plain 188-byte ones), and every audio track of the
/// input kept as audio (a PCM track second of two became a data stream in MPEG-TS).
#[test]
fn containers_are_written_in_what_players_decode() {
    let dir = TempDir::new("containers");
    let (_, plain) = two_frame_video(&dir, "plain.mp4");
    let hd = dir.join("hd.mkv");
    let tags = "-colorspace bt709 -color_primaries bt709 -color_trc bt709";
    let encode = format!("-c:v libx264 -pix_fmt yuv420p -vf scale=out_color_matrix=bt709 {tags}");
    ffmpeg("", &plain, &encode, &hd);
    let job = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n1,1.25,-1.9\n");
    job.cmd(&hd, "hd_out.mkv").ok();
    assert_eq!(
        probe_video(&dir.join("hd_out.mkv"), "codec_name,pix_fmt,color_space"),
        "h264,yuv420p,bt709"
    );
    let reference = video_frames(&dir.join("hd_out.mkv"));
    job.cmd(&hd, "hd_out.mp4").ok();
    for (a, b) in video_frames(&dir.join("hd_out.mp4")).iter().zip(&reference) {
        let d = mean_abs_diff(a, b);
        assert!(d <= SAME_FRAMES_MEAN_ABS, "MKV against MP4: {d}");
    }
    job.cmd(&plain, "out.webm").ok();
    assert_eq!(
        probe_video(&dir.join("out.webm"), "codec_name,profile,pix_fmt"),
        "vp9,Profile 0,yuv420p"
    );
    assert_eq!(video_frames(&dir.join("out.webm")).len(), 2);
    job.cmd(&plain, "out.m2ts").ok();
    let bytes = std::fs::read(dir.join("out.m2ts")).expect("m2ts");
    assert!(
        bytes.len() % 192 == 0 && bytes[4] == 0x47 && bytes[196] == 0x47,
        "not 192-byte packets"
    );
    // Two sound tracks, PCM second: both stay audio in MPEG-TS.
    let two = dir.join("two.mkv");
    let tones = "-f lavfi -i sine=f=440:d=0.4 -f lavfi -i sine=f=880:d=0.4";
    ffmpeg(
        tones,
        &plain,
        "-map 2:v -map 0:a -map 1:a -c:v copy -c:a:0 aac -c:a:1 pcm_s16le",
        &two,
    );
    job.cmd(&two, "two_out.ts").ok();
    let out = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-show_entries",
            "stream=index,codec_type,codec_name",
        ])
        .args(["-of", "csv=p=0"])
        .arg(dir.join("two_out.ts"))
        .output()
        .expect("ffprobe");
    let listed = String::from_utf8_lossy(&out.stdout);
    let kinds: std::collections::BTreeSet<&str> = listed.lines().map(str::trim).collect();
    let audio: Vec<&&str> = kinds.iter().filter(|k| k.ends_with(",audio")).collect();
    assert_eq!(audio.len(), 2, "{kinds:?}");
    assert!(!listed.contains("data"), "{listed}");
    // Each track judged alone: the AAC one copied (TS holds AAC), only the PCM one encoded (it
    // took MPEG-TS's MP2 for both); into MP4 the AAC track's packets are the input's.
    assert!(
        audio.iter().any(|k| k.contains(",aac,")) && audio.iter().any(|k| k.contains(",mp2,")),
        "{kinds:?}"
    );
    job.cmd(&two, "two_out.mp4").ok();
    assert_eq!(
        packets_md5(&dir.join("two_out.mp4"), "0:a:0"),
        packets_md5(&two, "0:a:0")
    );
}

/// The codec's noise between a levelled frame of two videos that are not the same sequence (the
/// encoder's rate control differs): measured 1.2-1.4 levels, against 7.3 from the other frame.
const RE_ENCODED_MEAN_ABS: f64 = 3.0;

/// The MD5 of `path`'s audio packets as stored (a stream copy into `ffmpeg`'s md5 muxer).
fn audio_md5(path: &Path) -> String {
    packets_md5(path, "0:a")
}

/// The MD5 of the packets of `path`'s streams `map` names (`0:a`, `0:a:0`), as stored.
fn packets_md5(path: &Path, map: &str) -> String {
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args(["-map", map, "-c", "copy", "-f", "md5", "-"])
        .output()
        .expect("ffmpeg");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// A levelled video keeps its input's sound: copied as it is where the container holds its codec
/// (AAC into MP4, PCM into MOV), encoded anew where it does not (PCM into MPEG-TS, which
/// `ffmpeg` would copy as a data stream, and into MP4); the frames are those of the silent input.
#[test]
fn a_levelled_video_keeps_its_sound() {
    let dir = TempDir::new("sound");
    let (_, silent) = two_frame_video(&dir, "silent.mp4");
    let tone = "-f lavfi -i sine=f=440:d=0.4";
    let aac = dir.join("aac.mp4");
    ffmpeg(tone, &silent, "-map 1:v -map 0:a -c:v copy -c:a aac", &aac);
    let pcm = dir.join("pcm.mov");
    ffmpeg(
        tone,
        &silent,
        "-map 1:v -map 0:a -c:v copy -c:a pcm_s16le",
        &pcm,
    );
    assert_eq!(plumbline::video::probe(&silent).expect("probe").audio, None);
    let job = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n1,1.25,-1.9\n");
    job.cmd(&silent, "silent_out.mp4").ok();
    let reference = video_frames(&dir.join("silent_out.mp4"));
    assert_eq!(
        plumbline::video::probe(&dir.join("silent_out.mp4"))
            .expect("probe")
            .audio,
        None
    );
    for (input, output, codec, copied) in [
        (&aac, "aac_out.mp4", "aac", true),
        (&pcm, "pcm_out.mov", "pcm_s16le", true),
        (&pcm, "pcm_out.ts", "mp2", false),
        (&pcm, "pcm_out.mp4", "aac", false),
    ] {
        job.cmd(input, output).ok();
        let out = dir.join(output);
        let info = plumbline::video::probe(&out).expect("probe");
        assert_eq!(info.audio.as_deref(), Some(codec), "{output}");
        if copied {
            assert_eq!(
                audio_md5(&out),
                audio_md5(input),
                "{output}: sound not copied"
            );
        }
        let got = video_frames(&out);
        assert_eq!(got.len(), 2, "{output}");
        for (a, b) in got.iter().zip(&reference) {
            let d = mean_abs_diff(a, b);
            assert!(d <= SAME_FRAMES_MEAN_ABS, "{output}: {d}");
        }
    }
    // Pictures starting 0.4 s after the sound: times are the container's, the first frame shown
    // from 0 (two more frames at 5 fps), and the output's pictures start with its sound.
    let late = dir.join("late.mp4");
    ffmpeg(
        "-f lavfi -i sine=f=440:d=1 -itsoffset 0.4",
        &silent,
        "-map 1:v -map 0:a -c:v copy -c:a aac",
        &late,
    );
    let steady = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n1,1,-2\n");
    steady.cmd(&silent, "steady_out.mp4").ok();
    let reference = video_frames(&dir.join("steady_out.mp4"));
    steady.cmd(&late, "late_out.mp4").ok();
    let got = video_frames(&dir.join("late_out.mp4"));
    assert_eq!(got.len(), 4);
    for (i, g) in got.iter().enumerate() {
        let shown = i.saturating_sub(2);
        let d = mean_abs_diff(g, &reference[shown]);
        let other = mean_abs_diff(g, &reference[1 - shown]);
        eprintln!("late frame {i}: {d:.3} from frame {shown}, {other:.3} from the other");
        assert!(
            d <= RE_ENCODED_MEAN_ABS && d < other,
            "late frame {i}: {d}, {other}"
        );
    }
    let starts = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-show_entries",
            "stream=start_time",
            "-of",
            "csv=p=0",
        ])
        .arg(dir.join("late_out.mp4"))
        .output()
        .expect("ffprobe");
    let starts: Vec<f64> = String::from_utf8_lossy(&starts.stdout)
        .split_whitespace()
        .map(|v| v.parse().expect("start time"))
        .collect();
    assert_eq!(starts.len(), 2);
    assert!((starts[0] - starts[1]).abs() < 0.05, "{starts:?}");
}

/// A variable-frame-rate video (phones write them; here ten frames at 10 fps with half a second
/// missing after the fifth) is decoded at its constant rate on its own timeline: frame i shows the
/// scene at i / fps, the gap filled with repeats of the frame before it, so each frame's reading
/// (by `t`) is the one of its time. (`ffmpeg`'s constant-rate output timing, which the raw pipe had
/// before, showed frame 5 at 0.9 s, a frame early.)
/// What a levelled video does not keep of its input is said in a note on stderr, one line each,
/// where it was lost without a word: subtitles, data tracks and a cover picture (the output holds
/// the frames and the sound), and samples of more than 8 bits written into AVI's or MPEG's 8-bit
/// codec. A video that loses nothing gets no note.
#[test]
fn a_levelled_video_says_what_it_does_not_keep() {
    let dir = TempDir::new("video-notes");
    let (_, silent) = two_frame_video(&dir, "silent.mp4");
    let srt = dir.write("s.srt", "1\n00:00:00,000 --> 00:00:00,300\nhello\n");
    let subtitled = dir.join("subtitled.mp4");
    ffmpeg(
        &format!("-i {}", srt.display()),
        &silent,
        "-map 1:v -map 0:s -c:v copy -c:s mov_text",
        &subtitled,
    );
    let covered = dir.join("covered.mp4");
    ffmpeg(
        &format!("-i {}", subtitled.display()),
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene/view01.jpg"),
        "-map 0:v -map 0:s -map 1 -c copy -disposition:v:1 attached_pic",
        &covered,
    );
    let deep = dir.join("deep.mkv");
    // At 25 fps, a rate MPEG-1 has.
    ffmpeg(
        "",
        &silent,
        "-r 25 -c:v libx264 -pix_fmt yuv420p10le",
        &deep,
    );
    let job = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n1,1.25,-1.9\n");
    let notes = |input: &Path, output: &str| -> Vec<String> {
        let out = job.cmd(input, output).ok();
        let said = String::from_utf8_lossy(&out.stderr).into_owned();
        said.lines()
            .filter(|l| l.starts_with("note: "))
            .map(str::to_string)
            .collect()
    };
    assert_eq!(notes(&silent, "plain.mp4"), Vec::<String>::new());
    let kept = notes(&covered, "covered_out.mp4");
    assert_eq!(kept.len(), 1, "{kept:?}");
    assert!(
        kept[0].contains("not carried into")
            && kept[0].contains("subtitle (mov_text), video (mjpeg, a cover picture)"),
        "{kept:?}"
    );
    let info = plumbline::video::probe(&dir.join("covered_out.mp4")).expect("probe");
    assert!(info.dropped.is_empty(), "{:?}", info.dropped);
    for (output, codec) in [("deep.avi", "MPEG-4 Part 2"), ("deep.mpg", "MPEG-1")] {
        let said = notes(&deep, output);
        assert!(
            said.len() == 1
                && said[0].contains(codec)
                && said[0].contains("yuv420p10le input's samples are rounded to 8 bits"),
            "{output}: {said:?}"
        );
    }
    assert_eq!(notes(&deep, "deep_out.mkv"), Vec::<String>::new());
}

#[test]
fn a_variable_rate_video_is_decoded_on_its_timeline() {
    let dir = TempDir::new("vfr");
    let frames: Vec<Image> = (0..10).map(|i| frame(i, PixelFormat::Rgb8)).collect();
    let steady = dir.join("steady.mp4");
    make_video(&steady, &frames, 10);
    let gap = dir.join("gap.mkv");
    ffmpeg(
        "",
        &steady,
        "-vf setpts=(if(lt(N\\,5)\\,N\\,N+5))/10/TB -fps_mode vfr -c:v libx264 -preset ultrafast \
         -crf 4 -pix_fmt yuv444p",
        &gap,
    );
    let info = plumbline::video::probe(&gap).expect("probe");
    assert_eq!(info.fps, 10.0, "{}", info.rate);
    let got = video_frames(&gap);
    assert_eq!(got.len(), 15);
    // Frame i of the output against the source frame shown at i / 10 s.
    let shown = [0, 1, 2, 3, 4, 4, 4, 4, 4, 4, 5, 6, 7, 8, 9];
    for (i, (g, &s)) in got.iter().zip(&shown).enumerate() {
        let d = mean_abs_diff(g, &frames[s]);
        let others = frames
            .iter()
            .enumerate()
            .filter(|&(k, _)| k != s)
            .map(|(_, f)| mean_abs_diff(g, f))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d <= CODEC_MEAN_ABS && d < others,
            "frame {i}: {d} against {others}"
        );
    }
}

/// A variable-rate MP4 as phones write it: a 1/90000 time base, frame times a few milliseconds
/// off a 30 fps grid, B-frames, and no packet durations (`ffprobe` gives N/A). The stream's end
/// time is then its last frame's time, which lies before that frame's slot on the constant-rate
/// timeline, and the `fps` filter dropped the last frame without a word (11 of 12 came out);
/// decoding now pads the end and stops at the last frame's slot, so every frame comes out once.
#[test]
fn a_phone_style_variable_rate_mp4_keeps_its_last_frame() {
    let dir = TempDir::new("vfr-jitter");
    let frames: Vec<Image> = (0..12).map(|i| frame(i, PixelFormat::Rgb8)).collect();
    let steady = dir.join("steady.mp4");
    make_video(&steady, &frames, 30);
    let jittered = dir.join("jittered.mp4");
    ffmpeg(
        "",
        &steady,
        "-vf settb=1/90000,setpts=(N/30+0.006*sin(N*1.7))/TB -fps_mode passthrough \
         -enc_time_base 1/90000 -c:v libx264 -crf 4 -pix_fmt yuv420p",
        &jittered,
    );
    let got = video_frames(&jittered);
    assert_eq!(got.len(), frames.len(), "frames decoded");
    for (i, g) in got.iter().enumerate() {
        let nearest = (0..frames.len())
            .min_by(|&a, &b| mean_abs_diff(g, &frames[a]).total_cmp(&mean_abs_diff(g, &frames[b])))
            .expect("frames");
        assert_eq!(nearest, i, "output frame {i} shows source frame {nearest}");
    }
    // A steady video decodes to its frames and no more (the padding is never decoded).
    assert_eq!(video_frames(&steady).len(), frames.len());
}

/// The processes whose command line names `needle` (from /proc: the test needs no `pgrep`).
fn processes_naming(needle: &str) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        if let Ok(cmdline) = std::fs::read(e.path().join("cmdline")) {
            let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            if text.contains(needle) {
                out.push(text);
            }
        }
    }
    out
}

/// SIGTERM while a video is levelled: the run exits 143, its `ffmpeg` decoder and encoder stop
/// with it (left running, the encoder recreated its temporary after the handler removed it), and
/// the output folder holds nothing, at once and a moment later.
#[test]
fn a_video_stopped_by_sigterm_stops_its_ffmpeg_and_leaves_nothing() {
    let dir = TempDir::new("video_sigterm");
    let source = dir.join("long.mp4");
    let options = "-frames:v 900 -c:v libx264 -preset ultrafast -crf 20 -pix_fmt yuv420p";
    ffmpeg(
        "-f lavfi",
        Path::new("testsrc2=size=640x480:rate=30"),
        options,
        &source,
    );
    let cam =
        Camera::new(640, 480, 560.0, 560.0, 319.5, 239.5, camera().distortion).expect("camera");
    let job = VideoJob::new(&dir, &cam, "t,theta,phi\n0,1.5,-0.5\n100,2,-1\n");
    let out_dir = dir.join("out");
    std::fs::create_dir_all(&out_dir).expect("out");
    for delay_ms in [150u64, 600] {
        let mut child = job
            .cmd(&source, "out/levelled.mp4")
            .command()
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn");
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let killed = std::process::Command::new("kill")
            .arg("-TERM")
            .arg(child.id().to_string())
            .status();
        assert!(killed.is_ok_and(|s| s.success()), "kill -TERM");
        let status = child.wait().expect("wait");
        assert_eq!(
            status.code(),
            Some(128 + 15),
            "after {delay_ms} ms: {status:?}"
        );
        let needle = out_dir.display().to_string();
        for _ in 0..2 {
            let left: Vec<_> = std::fs::read_dir(&out_dir)
                .expect("out")
                .flatten()
                .map(|e| e.file_name())
                .collect();
            assert!(left.is_empty(), "after {delay_ms} ms: {left:?} left");
            let running = processes_naming(&needle);
            assert!(
                running.is_empty(),
                "after {delay_ms} ms, still running: {running:?}"
            );
            std::thread::sleep(std::time::Duration::from_millis(300));
        }
    }
}

/// An anamorphic HD clip tagged BT.709 (what camcorders and phones write): the levelled video keeps
/// its sample aspect ratio and colour tags, and is converted back to YUV with the clip's own matrix,
/// so players stretch and colour it as they did the input (untagged, players take an HD frame as
/// BT.709 and swscale's default conversion is BT.601).
#[test]
fn a_video_keeps_its_aspect_ratio_and_colour_tags() {
    let dir = TempDir::new("video_tags");
    let (_, plain) = two_frame_video(&dir, "plain.mp4");
    let tagged = dir.join("tagged.mp4");
    ffmpeg(
        "",
        &plain,
        "-c:v libx264 -pix_fmt yuv420p -vf setsar=4/3 -colorspace bt709 -color_primaries bt709 \
         -color_trc bt709 -color_range tv",
        &tagged,
    );
    let before = plumbline::video::probe(&tagged).expect("probe");
    assert_eq!(before.sample_aspect, Some((4, 3)));
    assert_eq!(before.colour.space.as_deref(), Some("bt709"));
    let job = VideoJob::new(&dir, &camera(), "t,theta,phi\n0,1,-2\n1,1.25,-1.9\n");
    for name in ["levelled.mp4", "levelled.mkv"] {
        job.cmd(&tagged, name).ok();
        let after = plumbline::video::probe(&dir.join(name)).expect("probe");
        assert_eq!(after.sample_aspect, Some((4, 3)), "{name}");
        if name.ends_with(".mp4") {
            assert_eq!(after.colour, before.colour, "{name}");
        }
        assert_eq!(video_frames(&dir.join(name)).len(), 2);
    }
}

/// A video whose frames change size mid-stream (two clips of different sizes joined, as a
/// transport stream allows): `ffmpeg` rescaled the second clip's frames to the first clip's size
/// and plumbline levelled them, squeezed 16:9 into 4:3, as if they were the camera's. Refused.
#[test]
fn a_video_that_changes_frame_size_is_refused() {
    let dir = TempDir::new("resized_video");
    let options = "-c:v libx264 -preset ultrafast -pix_fmt yuv420p -frames:v 10";
    let (first, second) = (dir.join("a.ts"), dir.join("b.ts"));
    ffmpeg(
        "-f lavfi",
        Path::new("testsrc2=size=160x120:rate=10"),
        options,
        &first,
    );
    let later = format!("{options} -output_ts_offset 1");
    ffmpeg(
        "-f lavfi",
        Path::new("testsrc2=size=320x180:rate=10"),
        &later,
        &second,
    );
    // Joined by the concat demuxer (joined byte for byte, the packet at the join is flagged
    // corrupt, which is refused as damage first: `damage_ffmpeg_reports_only_as_a_warning_...`).
    let list = dir.write(
        "list.txt",
        &format!("file '{}'\nfile '{}'\n", first.display(), second.display()),
    );
    let both = dir.join("joined.ts");
    ffmpeg("-f concat -safe 0", &list, "-c copy", &both);
    let small =
        Camera::new(160, 120, 140.0, 140.0, 79.5, 59.5, camera().distortion).expect("camera");
    refuses_video(
        &dir,
        &small,
        &both,
        "out.mp4",
        &["joined.ts", "changes frame size", "160x120", "cut it"],
    );
    // Each clip alone is levelled.
    let (out, _) = VideoJob::new(&dir, &small, "t,theta,phi\n0,1,-2\n100,1.25,-1.9\n")
        .cmd(&first, "first.mp4")
        .run_within(REFUSAL_LIMIT);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The 320x240 RGB8 frames of the video `source` as `ffmpeg` decodes them, through `dir/name`.
fn raw_frames(dir: &TempDir, source: &Path, name: &str) -> Vec<Image> {
    let raw = dir.join(name);
    ffmpeg("", source, "-f rawvideo -pix_fmt rgb24", &raw);
    let bytes = std::fs::read(&raw).expect("raw frames");
    bytes
        .chunks(320 * 240 * 3)
        .map(|c| Image::from_raw(320, 240, PixelFormat::Rgb8, c.to_vec()).expect("frame"))
        .collect()
}

/// A sample this far from the picture (of 255) is another picture's (the output codec's error on
/// the bar's edges stays well under it).
const FAR_LEVELS: u8 = 100;

/// Woven fields of a moving picture are deinterlaced before levelling (levelled as one picture,
/// two fields 1/50 s apart smear every moving edge into combs), one frame a frame, and the run says
/// so.
#[test]
fn an_interlaced_video_is_deinterlaced_frame_for_frame() {
    let dir = TempDir::new("interlaced_video");
    // 50 pictures a second of a white bar moving 16 pixels a picture, woven two by two into 25
    // frames (the top field first).
    let pictures: Vec<Image> = (0..16u32)
        .map(|n| {
            let mut img = Image::new(320, 240, PixelFormat::Rgb8);
            for (i, px) in img.data.chunks_mut(3).enumerate() {
                let x = i as u32 % 320;
                if (16 * n..16 * n + 40).contains(&x) {
                    px.fill(255);
                }
            }
            img
        })
        .collect();
    let raw = dir.join("pictures.rgb");
    let bytes: Vec<u8> = pictures
        .iter()
        .flat_map(|p| p.data.iter().copied())
        .collect();
    std::fs::write(&raw, bytes).expect("write");
    let woven = dir.join("woven.mp4");
    ffmpeg(
        "-f rawvideo -pix_fmt rgb24 -s 320x240 -r 50",
        &raw,
        "-vf tinterlace=interleave_top,setfield=tff -c:v libx264 -preset ultrafast -crf 0 \
         -flags +ildct+ilme -x264opts tff=1 -pix_fmt yuv444p",
        &woven,
    );
    let info = plumbline::video::probe(&woven).expect("probe");
    assert_eq!(info.interlaced.as_deref(), Some("tt"));
    let before = raw_frames(&dir, &woven, "woven.rgb");
    // A level camera (its optical axis the inclinometer's Y, its y axis down) reading level: the
    // identity, so the output is the picture itself.
    let flat =
        Camera::new(320, 240, 300.0, 300.0, 159.5, 119.5, Default::default()).expect("camera");
    let mut job = VideoJob::new(&dir, &flat, "t,theta,phi\n0,0,0\n100,0,0\n");
    let level = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    job.calib = write_calibration(&dir, &level);
    let out = job.cmd(&woven, "levelled.mp4").ok();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("deinterlaced (field order tt)"), "{said}");
    let after = video_frames(&dir.join("levelled.mp4"));
    assert_eq!(after.len(), before.len());
    // Frame k shows picture 2k (its top field's): deinterlaced, hardly a sample is far from that
    // picture; woven, every other row of the bar's edges is the next picture's.
    let far = |a: &Image, b: &Image| {
        a.data
            .iter()
            .zip(&b.data)
            .filter(|(&x, &y)| x.abs_diff(y) > FAR_LEVELS)
            .count()
    };
    for (k, (b, a)) in before.iter().zip(&after).enumerate() {
        let (woven, levelled) = (far(b, &pictures[2 * k]), far(a, &pictures[2 * k]));
        assert!(
            woven > 5000,
            "frame {k} is not woven: {woven} samples far from picture {}",
            2 * k
        );
        assert!(
            levelled < woven / 10,
            "frame {k}: {levelled} samples far from picture {} (woven {woven})",
            2 * k
        );
    }
}
