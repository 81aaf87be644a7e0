//! The `plumbline` command-line tool: a thin layer over the library (argument parsing, messages,
//! exit status). Every failure prints one line on stderr and exits non-zero.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use nalgebra::Matrix3;

use plumbline::correct::{correct_batch, Corrector, CorrectorOptions};
use plumbline::detect::files::{
    calibrate_from_images, detect_files, expand_inputs, readings_for, write_detections,
};
use plumbline::detect::overlay::draw_overlay;
use plumbline::detect::{DetectOptions, Detector};
use plumbline::experiments::practical::{compare, evaluate, PracticalOptions};
use plumbline::experiments::simulate::{simulate, write_simulation_report, SimulateOptions};
use plumbline::geometry::inclinometer::parse_scale;
use plumbline::geometry::rotation::format_matrix;
use plumbline::geometry::{parse_angle_deg, Reading};
use plumbline::gpu::{list_adapters, BackendChoice, GpuContext};
use plumbline::image::{read_image, write_image};
use plumbline::intrinsics::opencv::{fit_division, read_opencv};
use plumbline::intrinsics::{calibrate_from_boards, write_calibrated_camera};
use plumbline::io;
use plumbline::solve::{calibrate, SolverOptions};
use plumbline::warp::canvas::Canvas;
use plumbline::warp::gpu::GpuWarper;
use plumbline::warp::{warp_cpu, WarpMap};

#[derive(Parser)]
#[command(
    name = "plumbline",
    version,
    about = "Calibrate a camera-inclinometer mount from plumb lines, and level tilted images"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit the mounting rotation R_ic from plumb lines (an observations file, or detected in images)
    /// and inclinometer readings.
    Calibrate {
        /// Camera file (JSON: width, height, fx, fy, cx, cy, distortion).
        #[arg(long, value_name = "CAM")]
        camera: PathBuf,
        /// Observations file (JSON: images with readings and plumb-line endpoints).
        #[arg(
            long,
            value_name = "OBS",
            required_unless_present = "images",
            conflicts_with = "images"
        )]
        observations: Option<PathBuf>,
        /// Images (files or folders) to detect plumb lines in; needs --readings.
        #[arg(long, value_name = "DIR_OR_FILES", num_args = 1.., requires = "readings")]
        images: Vec<PathBuf>,
        /// Readings CSV (image,theta,phi) for --images.
        #[arg(long, value_name = "CSV")]
        readings: Option<PathBuf>,
        /// Readings are raw signed counts with this scale in degrees per count (e.g. 1/3600).
        #[arg(long, value_name = "SCALE")]
        counts_scale: Option<String>,
        /// Shortest plumb line used, pixels (the paper's D), with --images.
        #[arg(long, value_name = "PX")]
        min_length: Option<f64>,
        /// gpu, cpu or auto for detection, with --images.
        #[arg(long, default_value = "auto")]
        backend: BackendChoice,
        /// Also write the observations detected in --images.
        #[arg(long, value_name = "OBS")]
        observations_out: Option<PathBuf>,
        /// Where to write the calibration (JSON).
        #[arg(long, value_name = "CALIB")]
        output: PathBuf,
        /// Optional starting rotation, tried beside the automatic starts: nine numbers row-major
        /// ("1,0,0,0,0,1,0,-1,0", the paper's eq. 19) or a JSON file with an "R_ic" key.
        #[arg(long, value_name = "R")]
        initial: Option<String>,
        /// Use every line as given (plain least squares, no rejection of lines that are not plumb).
        #[arg(long)]
        no_robust: bool,
    },
    /// Find plumb lines in images and write them as an observations file.
    Detect {
        /// gpu, cpu or auto (GPU when an adapter exists).
        #[arg(long, default_value = "auto")]
        backend: BackendChoice,
        /// Camera file.
        #[arg(long, value_name = "CAM")]
        camera: PathBuf,
        /// Calibration: with --readings, each view votes about its predicted vanishing point.
        #[arg(long, value_name = "CALIB")]
        calib: Option<PathBuf>,
        /// Readings CSV (image,theta,phi); without it the observations' angles are null.
        #[arg(long, value_name = "CSV")]
        readings: Option<PathBuf>,
        /// Readings are raw signed counts with this scale in degrees per count (e.g. 1/3600).
        #[arg(long, value_name = "SCALE")]
        counts_scale: Option<String>,
        /// Shortest plumb line kept, pixels (the paper's D).
        #[arg(long, value_name = "PX")]
        min_length: Option<f64>,
        /// Observations file to write.
        #[arg(long, value_name = "OBS")]
        output: PathBuf,
        /// Folder for overlays: kept lines green, rejected red, one PNG per image.
        #[arg(long, value_name = "DIR")]
        overlay: Option<PathBuf>,
        /// Images (files or folders).
        #[arg(value_name = "IMAGE", required = true)]
        images: Vec<PathBuf>,
    },
    /// The perturbation experiment (Algorithm 2): noisy calibrations per group of views, Table 5 and
    /// Figure 11, on the given observations or on rendered street views.
    Simulate {
        /// Camera file.
        #[arg(long, value_name = "CAM")]
        camera: PathBuf,
        /// Observations to perturb (default: detect the lines of 12 rendered views of the camera
        /// mounted with System 1's R_ic at Table 3a's readings).
        #[arg(long, value_name = "OBS")]
        observations: Option<PathBuf>,
        /// Groups.
        #[arg(long, default_value_t = 5)]
        groups: usize,
        /// Views per group.
        #[arg(long, default_value_t = 5)]
        images: usize,
        /// Noise repetitions per group.
        #[arg(long, default_value_t = 10)]
        repetitions: usize,
        /// Standard deviation of the endpoint noise, pixels.
        #[arg(long, default_value_t = 1.0)]
        noise_px: f64,
        /// Seed of the noise.
        #[arg(long, default_value_t = 2018)]
        seed: u64,
        /// gpu, cpu or auto for detecting the rendered views' lines.
        #[arg(long, default_value = "auto")]
        backend: BackendChoice,
        /// Report folder (report.md, report.json, figures).
        #[arg(long, value_name = "REPORT_DIR")]
        output: PathBuf,
    },
    /// The practical experiment (Algorithm 3): calibrate on 2/3 of the images, level the rest,
    /// report the lines before and after (Tables 4 and 6) and the correction error of eq. (30).
    Evaluate(PracticalArgs),
    /// Table 7: the proposed levelling beside the PCA, Hough and Radon image-only baselines on the
    /// held-out images: time and correction error per method, corrected frames per method.
    Compare(PracticalArgs),
    /// Camera intrinsics and the division lambda from chessboard photos (Zhang's method).
    CalibrateCamera {
        /// Inner corners of the board, COLSxROWS (e.g. 9x6).
        #[arg(long, value_name = "COLSxROWS")]
        board: String,
        /// Side of a square, metres.
        #[arg(long, value_name = "M")]
        square: f64,
        /// Camera file to write (with the quality figures).
        #[arg(long, value_name = "CAM")]
        output: PathBuf,
        /// Board photos (files or folders).
        #[arg(value_name = "IMAGES", required = true)]
        images: Vec<PathBuf>,
    },
    /// Convert an OpenCV calibration (YAML or JSON) into a camera file, fitting the division lambda.
    ImportCamera {
        /// OpenCV calibration: camera_matrix, distortion_coefficients, image_width / image_height.
        #[arg(long, value_name = "FILE")]
        opencv: PathBuf,
        /// Camera file to write.
        #[arg(long, value_name = "CAM")]
        output: PathBuf,
    },
    /// List the GPU adapters wgpu can open.
    Devices,
    /// Warp an image by a homography (input pixel -> output pixel), bilinear, one pass.
    Warp {
        /// gpu, cpu or auto (GPU when an adapter exists).
        #[arg(long, default_value = "auto")]
        backend: BackendChoice,
        /// Homography file (JSON: {"H": [[...], [...], [...]]}).
        #[arg(long, value_name = "H")]
        homography: PathBuf,
        /// Input image (PNG, JPEG, TIFF, PNM).
        #[arg(long, value_name = "IMG")]
        input: PathBuf,
        /// Output image; the extension picks the format.
        #[arg(long, value_name = "IMG")]
        output: PathBuf,
        /// Output size WxH (default: the input's).
        #[arg(long, value_name = "WxH")]
        size: Option<String>,
    },
    /// Level tilted frames: undistortion and the levelling homography in one resampling pass.
    Correct {
        /// gpu, cpu or auto (GPU when an adapter exists).
        #[arg(long, default_value = "auto")]
        backend: BackendChoice,
        /// Camera file.
        #[arg(long, value_name = "CAM")]
        camera: PathBuf,
        /// Calibration file (from `plumbline calibrate`).
        #[arg(long, value_name = "CALIB")]
        calib: PathBuf,
        /// Inclinometer reading of a single frame: THETA,PHI in degrees (decimal or DMS).
        #[arg(
            long,
            value_name = "THETA,PHI",
            allow_hyphen_values = true,
            conflicts_with = "readings"
        )]
        tilt: Option<String>,
        /// Readings CSV (image,theta,phi) for a folder of frames.
        #[arg(long, value_name = "CSV")]
        readings: Option<PathBuf>,
        /// Readings are raw signed counts with this scale in degrees per count (e.g. 1/3600).
        #[arg(long, value_name = "SCALE")]
        counts_scale: Option<String>,
        /// Input image, or folder with --readings.
        #[arg(long, value_name = "IMG|DIR")]
        input: PathBuf,
        /// Output image, or folder with --readings.
        #[arg(long, value_name = "IMG|DIR")]
        output: PathBuf,
        /// Write the homography used (undistorted input pixel -> output pixel), single frame only.
        #[arg(long, value_name = "H", conflicts_with = "readings")]
        homography_out: Option<PathBuf>,
        /// Canvas holding the whole corrected frame.
        #[arg(long, conflicts_with = "crop")]
        fit: bool,
        /// Largest rectangle with no empty pixels.
        #[arg(long)]
        crop: bool,
        /// Heading rotation alpha in degrees (default: keep the camera's heading).
        #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
        alpha: Option<f64>,
    },
    /// Run the main job end to end on a synthetic System 1 rig with known truth.
    Demo {
        /// Folder for the demo's files.
        #[arg(long, value_name = "DIR", default_value = "plumbline-demo")]
        output: PathBuf,
    },
}

/// Lines detected in 12 rendered street views of `camera` mounted with System 1's R_ic at Table 3a's
/// readings, and that R_ic.
/// The arguments `evaluate` and `compare` share.
#[derive(clap::Args)]
struct PracticalArgs {
    /// Camera file.
    #[arg(long, value_name = "CAM")]
    camera: PathBuf,
    /// Folder of images.
    #[arg(long, value_name = "DIR")]
    images: PathBuf,
    /// Readings CSV (image,theta,phi).
    #[arg(long, value_name = "CSV")]
    readings: PathBuf,
    /// Shortest plumb line, pixels (the paper's D).
    #[arg(long, value_name = "PX")]
    min_length: Option<f64>,
    /// gpu, cpu or auto.
    #[arg(long, default_value = "auto")]
    backend: BackendChoice,
    /// Report folder.
    #[arg(long, value_name = "REPORT_DIR")]
    output: PathBuf,
}

impl PracticalArgs {
    fn camera_and_options(&self) -> Result<(plumbline::geometry::Camera, PracticalOptions)> {
        Ok((
            io::read_camera(&self.camera)?,
            PracticalOptions {
                detect: detect_options(self.min_length),
                backend: self.backend,
            },
        ))
    }
}

fn rendered_views(
    camera: &plumbline::geometry::Camera,
    backend: BackendChoice,
) -> Result<(Vec<plumbline::solve::ImageObservation>, Matrix3<f64>)> {
    let truth = plumbline::synth::system1_r_ic();
    let mut det = Detector::new(*camera, DetectOptions::default(), backend)?;
    let mut views = Vec::new();
    for (i, reading) in plumbline::synth::system1_readings().into_iter().enumerate() {
        let scene = plumbline::render::FacadeScene::street(100 + i as u64);
        let img = scene.render(
            camera,
            &truth,
            &reading,
            plumbline::image::PixelFormat::Gray8,
            i as u64,
        )?;
        views.push(plumbline::solve::ImageObservation {
            name: format!("rendered{:02}", i + 1),
            reading,
            lines: det.detect(&img, None)?.plumb_lines(),
        });
    }
    Ok((views, truth))
}

fn detect_options(min_length: Option<f64>) -> DetectOptions {
    let mut o = DetectOptions::default();
    if let Some(m) = min_length {
        o.min_length_px = m;
    }
    o
}

fn readings_options(counts_scale: Option<&str>) -> Result<io::ReadingsOptions> {
    Ok(io::ReadingsOptions {
        degrees_per_count: counts_scale.map(parse_scale).transpose()?,
    })
}

/// A progress bar on stderr when it is a terminal.
fn progress(stage: &str, unit: &str, done: usize, total: usize, start: std::time::Instant) {
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return;
    }
    let width = 30;
    let filled = done * width / total.max(1);
    let rate = done as f64 / start.elapsed().as_secs_f64().max(1e-9);
    let _ = write!(
        std::io::stderr(),
        "\r{stage} [{}{}] {done}/{total} {unit}, {rate:.1} {unit}/s",
        "=".repeat(filled),
        " ".repeat(width - filled)
    );
    if done == total {
        let _ = writeln!(std::io::stderr());
    }
}

fn parse_initial(text: &str) -> Result<Matrix3<f64>> {
    let numbers: Vec<&str> = text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .collect();
    if numbers.len() == 9 && numbers.iter().all(|s| s.parse::<f64>().is_ok()) {
        let v: Vec<f64> = numbers.iter().filter_map(|s| s.parse().ok()).collect();
        return Ok(Matrix3::from_row_slice(&v));
    }
    let path = Path::new(text);
    if !path.exists() {
        bail!("--initial {text:?}: neither nine numbers nor an existing JSON file with an \"R_ic\" key");
    }
    io::read_calibration(path)
        .map(|c| c.r_ic)
        .with_context(|| format!("--initial {}", path.display()))
}

fn parse_size(text: &str) -> Result<(u32, u32)> {
    let bad = || {
        anyhow::anyhow!("--size {text:?}: expected WxH with positive whole numbers, e.g. 4090x3072")
    };
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok((w, h))
}

fn parse_tilt(text: &str) -> Result<Reading> {
    let (t, p) = text
        .split_once(',')
        .ok_or_else(|| anyhow::anyhow!("--tilt {text:?}: expected THETA,PHI in degrees"))?;
    let theta = parse_angle_deg(t).with_context(|| "--tilt theta")?;
    let phi = parse_angle_deg(p).with_context(|| "--tilt phi")?;
    Reading::new(theta, phi).with_context(|| "--tilt")
}

/// Says once on stderr that `auto` fell back to the CPU.
fn note_fallback(reason: Option<&str>) {
    if let Some(r) = reason {
        let _ = writeln!(std::io::stderr(), "plumbline: {r}; using the CPU backend");
    }
}

fn run(cli: Cli) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match cli.command {
        Command::Calibrate {
            camera,
            observations,
            images,
            readings,
            counts_scale,
            min_length,
            backend,
            observations_out,
            output,
            initial,
            no_robust,
        } => {
            let options = SolverOptions {
                initial: initial.as_deref().map(parse_initial).transpose()?,
                robust: !no_robust,
                ..SolverOptions::default()
            };
            let cam = io::read_camera(&camera)?;
            let mut found_first: Option<Vec<usize>> = None;
            let (cal, views) = match observations {
                Some(obs) => {
                    io::ensure_not_input(&output, &[&camera, &obs])?;
                    let views = io::read_observations(&obs)?;
                    let cal = calibrate(&cam, &views, &options)
                        .with_context(|| format!("calibrating from {}", obs.display()))?;
                    (cal, views)
                }
                None => {
                    let csv = readings.context("--images needs --readings CSV")?;
                    let files = expand_inputs(&images)?;
                    let mut inputs: Vec<&std::path::Path> =
                        files.iter().map(|f| f.as_path()).collect();
                    inputs.push(&camera);
                    inputs.push(&csv);
                    io::ensure_not_input(&output, &inputs)?;
                    let rows =
                        io::read_readings(&csv, &readings_options(counts_scale.as_deref())?)?;
                    let per_file = readings_for(&files, &rows, &csv)?;
                    let mut detector = Detector::new(cam, detect_options(min_length), backend)?;
                    note_fallback(detector.fallback_reason());
                    let start = std::time::Instant::now();
                    let result = calibrate_from_images(
                        &mut detector,
                        &files,
                        &per_file,
                        &options,
                        |stage, d, t| progress(stage, "images", d, t, start),
                    )
                    .context("calibrating from images")?;
                    if let Some(p) = &observations_out {
                        write_detections(p, &result.detections)?;
                    }
                    found_first = Some(result.first_round_lines.clone());
                    (result.calibration, result.observations)
                }
            };
            io::write_calibration(&output, &cal, &views)?;
            let _ = write!(out, "R_ic =\n{}", format_matrix(&cal.r_ic, "  "));
            let _ = writeln!(out, "{}", cal.euler_summary());
            let _ = writeln!(
                out,
                "misalignment from the nearest axis-aligned mount: {:.4}°",
                cal.misalignment.to_degrees()
            );
            let _ = writeln!(
                out,
                "views used {}/{}, lines used {}/{} ({} rejected), residual RMS {:.3} px",
                cal.images_used,
                cal.images_total,
                cal.lines_used,
                cal.lines_total,
                cal.rejected.len(),
                cal.residual_rms_px
            );
            for (i, v) in cal.views.iter().enumerate() {
                let first = found_first
                    .as_ref()
                    .map(|f| format!("  (first round {:>3})", f[i]))
                    .unwrap_or_default();
                let _ = writeln!(
                    out,
                    "  {:<24} lines found {:>3}  used {:>3}  rms {:.3} px{first}",
                    v.name, v.lines, v.used, v.rms_px
                );
            }
            let _ = writeln!(out, "wrote {}", output.display());
        }
        Command::Detect {
            backend,
            camera,
            calib,
            readings,
            counts_scale,
            min_length,
            output,
            overlay,
            images,
        } => {
            let files = expand_inputs(&images)?;
            let mut inputs: Vec<&std::path::Path> = files.iter().map(|f| f.as_path()).collect();
            inputs.push(&camera);
            io::ensure_not_input(&output, &inputs)?;
            let cam = io::read_camera(&camera)?;
            let per_file = match &readings {
                Some(csv) => {
                    let rows = io::read_readings(csv, &readings_options(counts_scale.as_deref())?)?;
                    Some(readings_for(&files, &rows, csv)?)
                }
                None => None,
            };
            let r_ic = calib
                .as_ref()
                .map(|c| io::read_calibration(c).map(|s| s.r_ic))
                .transpose()?;
            if r_ic.is_some() && per_file.is_none() {
                let _ = writeln!(
                    std::io::stderr(),
                    "note: --calib without --readings cannot predict vanishing points; detecting without it"
                );
            }
            let mut detector = Detector::new(cam, detect_options(min_length), backend)?;
            note_fallback(detector.fallback_reason());
            let start = std::time::Instant::now();
            let found = detect_files(
                &mut detector,
                &files,
                per_file.as_deref(),
                r_ic.as_ref(),
                |d, t| progress("detecting", "images", d, t, start),
            )?;
            write_detections(&output, &found)?;
            if let Some(dir) = &overlay {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                for f in &found {
                    let frame = read_image(&f.path)?;
                    let img = draw_overlay(&frame, &cam, &f.detection);
                    let stem = io::file_stem_of(&f.path);
                    write_image(&img, &dir.join(format!("{stem}.png")))?;
                }
            }
            let mut total = (0, 0);
            for f in &found {
                let kept = f.detection.plumb_lines().len();
                total.0 += f.detection.lines.len();
                total.1 += kept;
                let _ = writeln!(
                    out,
                    "  {:<24} lines {:>4}  plumb {:>4}",
                    f.name,
                    f.detection.lines.len(),
                    kept
                );
            }
            let _ = writeln!(
                out,
                "{} image(s): {} lines, {} plumb ({}); wrote {}",
                found.len(),
                total.0,
                total.1,
                detector.engine_name(),
                output.display()
            );
            if found.iter().all(|f| f.detection.plumb_lines().is_empty()) {
                bail!(
                    "no plumb lines found in any image (none at least {} px long); photograph long vertical \
                     edges or lower --min-length",
                    detector.options().min_length_px
                );
            }
        }
        Command::Simulate {
            camera,
            observations,
            groups,
            images,
            repetitions,
            noise_px,
            seed,
            backend,
            output,
        } => {
            let cam = io::read_camera(&camera)?;
            let options = SimulateOptions {
                groups,
                images_per_group: images,
                repetitions,
                noise_px,
                seed,
            };
            options.validate()?;
            let (views, truth, source) = match &observations {
                Some(obs) => (
                    io::read_observations(obs)?,
                    None,
                    format!("Observations {}", obs.display()),
                ),
                None => {
                    let (views, truth) = rendered_views(&cam, backend)?;
                    (
                        views,
                        Some(truth),
                        format!(
                            "Lines detected in 12 rendered street views of the camera of {} mounted with System 1's R_ic (eq. 26) at the readings of Table 3a",
                            camera.display()
                        ),
                    )
                }
            };
            let start = std::time::Instant::now();
            let sim = simulate(&cam, &views, truth, &options, |d, t| {
                progress("simulating", "calibrations", d, t, start)
            })?;
            let files = write_simulation_report(&output, &sim, &source)?;
            let a = sim.average_std_deg;
            let _ = writeln!(
                out,
                "{} groups x {} views x {} repetitions, sigma {} px: average std yaw {:.4}°, pitch {:.4}°, roll {:.4}° (paper: 0.9276, 0.4029, 1.0732); {:.1} s",
                groups, images, repetitions, noise_px, a[0], a[1], a[2], sim.seconds
            );
            let _ = writeln!(
                out,
                "wrote {}",
                files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        Command::Evaluate(a) => {
            let (cam, o) = a.camera_and_options()?;
            let start = std::time::Instant::now();
            let ev = evaluate(&cam, &a.images, &a.readings, &a.output, &o)?;
            let _ = writeln!(
                out,
                "calibrated on {} images, levelled {} held out: correction error E = {:.3} px over {} lines; {:.1} s",
                ev.calibration_images.len(),
                ev.held_out.len(),
                ev.correction_error_px,
                ev.held_out.iter().map(|h| h.detected_after.len()).sum::<usize>(),
                start.elapsed().as_secs_f64()
            );
            let _ = writeln!(out, "wrote {}", a.output.join("report.md").display());
        }
        Command::Compare(a) => {
            let (cam, o) = a.camera_and_options()?;
            let results = compare(&cam, &a.images, &a.readings, &a.output, &o)?;
            for r in &results {
                let _ = writeln!(
                    out,
                    "  {:<9} time {:8.3} s  correction error {:.3} px ({} lines)",
                    r.name, r.time_s, r.correction_error_px, r.lines
                );
            }
            let _ = writeln!(out, "wrote {}", a.output.join("report.md").display());
        }
        Command::CalibrateCamera {
            board,
            square,
            output,
            images,
        } => {
            let (cols, rows) = parse_size(&board).context("--board")?;
            let files = expand_inputs(&images)?;
            let inputs: Vec<&Path> = files.iter().map(|f| f.as_path()).collect();
            io::ensure_not_input(&output, &inputs)?;
            let cal = calibrate_from_boards(&files, cols as usize, rows as usize, square)?;
            for n in &cal.not_found {
                let _ = writeln!(std::io::stderr(), "note: {n}");
            }
            write_calibrated_camera(&output, &cal, (cols as usize, rows as usize, square))?;
            let r = &cal.result;
            let _ = writeln!(
                out,
                "fx {:.3} ± {:.3}, fy {:.3} ± {:.3}, cx {:.3} ± {:.3}, cy {:.3} ± {:.3}, lambda {:.5} ± {:.5}",
                r.camera.fx,
                r.std[0],
                r.camera.fy,
                r.std[1],
                r.camera.cx,
                r.std[2],
                r.camera.cy,
                r.std[3],
                r.camera.distortion.lambda(),
                r.std[4]
            );
            for (n, rms, max) in &r.per_view {
                let _ = writeln!(out, "  {n:<24} rms {rms:.3} px  max {max:.3} px");
            }
            let _ = writeln!(
                out,
                "boards found {}/{}, RMS reprojection error {:.3} px; wrote {}",
                r.per_view.len(),
                files.len(),
                r.rms_px,
                output.display()
            );
        }
        Command::ImportCamera { opencv, output } => {
            io::ensure_not_input(&output, &[&opencv])?;
            let cal = read_opencv(&opencv)?;
            let (cam, worst) = fit_division(&cal)?;
            io::write_camera(&output, &cam)?;
            let _ = writeln!(
                out,
                "fx {:.3}, fy {:.3}, cx {:.3}, cy {:.3}; division lambda {:.5} fitted to OpenCV's k1..k6, p1, p2: \
                 largest disagreement {:.3} px over the image (RMS {:.3} px); wrote {}",
                cam.fx,
                cam.fy,
                cam.cx,
                cam.cy,
                cam.distortion.lambda(),
                worst.max_px,
                worst.rms_px,
                output.display()
            );
        }
        Command::Devices => {
            let adapters = list_adapters();
            if adapters.is_empty() {
                let _ = writeln!(out, "no GPU adapters (the CPU backend is always available)");
            }
            for (i, (info, limits)) in adapters.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "{i}: {} ({:?}, {:?}), driver {} {}; max storage binding {} MiB, max buffer {} MiB",
                    info.name,
                    info.backend,
                    info.device_type,
                    info.driver,
                    info.driver_info,
                    limits.max_storage_buffer_binding_size >> 20,
                    limits.max_buffer_size >> 20
                );
            }
        }
        Command::Warp {
            backend,
            homography,
            input,
            output,
            size,
        } => {
            io::ensure_not_input(&output, &[&input])?;
            plumbline::image::format_for_path(&output)?;
            let h = io::read_homography(&homography)?;
            let src = read_image(&input)?;
            let out_size = match size {
                Some(s) => parse_size(&s)?,
                None => (src.width, src.height),
            };
            let map = WarpMap::homography(&h, (src.width, src.height), out_size)
                .with_context(|| homography.display().to_string())?;
            let gpu = match backend {
                BackendChoice::Cpu => None,
                BackendChoice::Gpu => Some(GpuContext::new_headless()?),
                BackendChoice::Auto => match GpuContext::new_headless() {
                    Ok(c) => Some(c),
                    Err(e) => {
                        note_fallback(Some(&e.to_string()));
                        None
                    }
                },
            };
            let img = match gpu {
                Some(ctx) => GpuWarper::new(&ctx.device, &ctx.queue)?.warp(&map, &src)?,
                None => warp_cpu(&map, &src)?,
            };
            write_image(&img, &output)?;
        }
        Command::Correct {
            backend,
            camera,
            calib,
            tilt,
            readings,
            counts_scale,
            input,
            output,
            homography_out,
            fit,
            crop,
            alpha,
        } => {
            let cam = io::read_camera(&camera)?;
            let cal = io::read_calibration(&calib)?;
            let canvas = if fit {
                Canvas::Fit
            } else if crop {
                Canvas::Crop
            } else {
                Canvas::Same
            };
            let options = CorrectorOptions {
                backend,
                canvas,
                alpha: alpha.map(f64::to_radians),
            };
            match (tilt, readings) {
                (Some(tilt), None) => {
                    let reading = parse_tilt(&tilt)?;
                    io::ensure_not_input(&output, &[&input, &camera, &calib])?;
                    plumbline::image::format_for_path(&output)?;
                    let frame = read_image(&input)?;
                    let mut corrector = Corrector::new(cam, cal.r_ic, options)?;
                    note_fallback(corrector.fallback_reason());
                    let (img, h) = corrector
                        .correct(&frame, &reading)
                        .with_context(|| input.display().to_string())?;
                    write_image(&img, &output)?;
                    if let Some(hp) = homography_out {
                        io::write_homography(&hp, &h)?;
                    }
                }
                (None, Some(csv)) => {
                    let rows = io::read_readings(&csv, &readings_options(counts_scale.as_deref())?)?;
                    let mut corrector = Corrector::new(cam, cal.r_ic, options)?;
                    note_fallback(corrector.fallback_reason());
                    let start = std::time::Instant::now();
                    let report = correct_batch(&mut corrector, &rows, &input, &output, |done, total| {
                        progress("correcting", "frames", done, total, start)
                    })?;
                    let _ = writeln!(
                        out,
                        "corrected {} frame(s) into {} ({})",
                        report.written.len(),
                        output.display(),
                        corrector.engine_name()
                    );
                    if !report.failed.is_empty() {
                        for f in &report.failed[1..] {
                            let _ = writeln!(std::io::stderr(), "error: {f}");
                        }
                        bail!(
                            "{} of {} frame(s) failed; first: {}",
                            report.failed.len(),
                            report.failed.len() + report.written.len(),
                            report.failed[0]
                        );
                    }
                }
                _ => bail!("correct needs either --tilt THETA,PHI (one frame) or --readings CSV (a folder)"),
            }
        }
        Command::Demo { output } => {
            let report = plumbline::demo::run_demo(&output)?;
            let _ = write!(out, "{}", report.text);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    // Mesa's device-select layer complains on stderr when XDG_RUNTIME_DIR is unset; it only matters
    // for choosing among several GPUs, which wgpu does itself.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none()
        && std::env::var_os("NODEVICE_SELECT").is_none()
    {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
