//! Real-photo check on the York Urban training half (`../shared/data/yud-train`, or `PLUMBLINE_YUD_DIR`),
//! scored as that folder's README says: recall of the hand-labelled vertical segments (>= 40 px; found
//! when a detected segment has both endpoints within 2 px of the labelled line and overlaps at least
//! half of the shorter), precision of the detected segments (plumb when the interpretation plane
//! contains `up_cam` within 1°), for all detected segments and for the ones the consensus kept; then
//! calibration of seeded random mounts from the labelled segments (the oracle), from the detected plumb
//! segments and through `calibrate_from_images` (the `calibrate --images` path, two rounds).
//!
//! `VERBOSE=1` prints a row per photo; `MOUNTS=n` (default 5); `MIN_LENGTH` (default 30 px); `LINE_TOL_PX` (default 2); `MISSED=1` lists the labels missed with a detection 2-6 px off; `OVERLAYS=dir` writes overlays of the
//! three photos with the lowest recall of kept lines (and those named in `OVERLAY_PHOTOS=a,b`) (detected green/red, missed labelled segments blue).
use std::path::PathBuf;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use plumbline::detect::files::calibrate_from_images;
use plumbline::detect::overlay::draw_overlay;
use plumbline::detect::{DetectOptions, Detection, Detector};
use plumbline::geometry::rotation::rotation_angle_between;
use plumbline::geometry::{Camera, Distortion, Reading};
use plumbline::image::{read_image, write_image, Image};
use plumbline::solve::{calibrate, ImageObservation, SolverOptions};
use plumbline::synth::Rng;
use plumbline::BackendChoice;

const MIN_LABEL_PX: f64 = 40.0;
/// The README's 2 px; `LINE_TOL_PX=x` for a sensitivity check.
fn line_tol_px() -> f64 {
    static TOL: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *TOL.get_or_init(|| {
        std::env::var("LINE_TOL_PX")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(2.0)
    })
}
const PLANE_TOL_DEG: f64 = 1.0;

/// A setting from the environment (`WEAK`, `FLIP_GAP`, `CONSENSUS_PX`: detection settings to compare), else `default`.
fn env_f64(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

struct Photo {
    name: String,
    path: PathBuf,
    up: Vector3<f64>,
    labels: Vec<[f64; 4]>,
}

fn length(s: &[f64; 4]) -> f64 {
    (s[2] - s[0]).hypot(s[3] - s[1])
}

/// Whether `d` lies on the line of `l` (both endpoints within 2 px) and overlaps at least half the shorter.
fn matches(l: &[f64; 4], d: &[f64; 4]) -> bool {
    let len = length(l);
    let (ux, uy) = ((l[2] - l[0]) / len, (l[3] - l[1]) / len);
    let perp = |x: f64, y: f64| ((x - l[0]) * uy - (y - l[1]) * ux).abs();
    if perp(d[0], d[1]) > line_tol_px() || perp(d[2], d[3]) > line_tol_px() {
        return false;
    }
    let t = |x: f64, y: f64| (x - l[0]) * ux + (y - l[1]) * uy;
    let (t0, t1) = {
        let (a, b) = (t(d[0], d[1]), t(d[2], d[3]));
        (a.min(b), a.max(b))
    };
    let overlap = t1.min(len) - t0.max(0.0);
    overlap >= 0.5 * len.min(length(d))
}

/// Angle (degrees) between `up` and the interpretation plane of `s`.
fn plane_angle_deg(k_inv: &Matrix3<f64>, up: &Vector3<f64>, s: &[f64; 4]) -> f64 {
    let n = (k_inv * Vector3::new(s[0], s[1], 1.0)).cross(&(k_inv * Vector3::new(s[2], s[3], 1.0)));
    (n.dot(up).abs() / n.norm()).min(1.0).asin().to_degrees()
}

#[derive(Default, Clone, Copy)]
struct Score {
    labels: usize,
    found: usize,
    segments: usize,
    plumb: usize,
}

impl Score {
    fn add(&mut self, o: &Score) {
        self.labels += o.labels;
        self.found += o.found;
        self.segments += o.segments;
        self.plumb += o.plumb;
    }
    fn recall(&self) -> f64 {
        self.found as f64 / self.labels.max(1) as f64
    }
    fn precision(&self) -> f64 {
        self.plumb as f64 / self.segments.max(1) as f64
    }
}

/// Mean absolute step in gray level across `l` (samples 2 px either side, every 2 px along it).
fn contrast(gray: &Image, l: &[f64; 4]) -> f64 {
    let len = length(l);
    let (ux, uy) = ((l[2] - l[0]) / len, (l[3] - l[1]) / len);
    let at = |x: f64, y: f64| {
        let (x, y) = (x.round(), y.round());
        if x < 0.0 || y < 0.0 || x >= gray.width as f64 || y >= gray.height as f64 {
            None
        } else {
            Some(gray.data[y as usize * gray.width as usize + x as usize] as f64)
        }
    };
    let (mut sum, mut n) = (0.0, 0);
    let mut t = 0.0;
    while t <= len {
        let (x, y) = (l[0] + t * ux, l[1] + t * uy);
        if let (Some(a), Some(b)) = (
            at(x + 2.0 * uy, y - 2.0 * ux),
            at(x - 2.0 * uy, y + 2.0 * ux),
        ) {
            sum += (a - b).abs();
            n += 1;
        }
        t += 2.0;
    }
    sum / n.max(1) as f64
}

/// Why a labelled segment was missed: a detection on its line but too short an overlap
/// ("fragmented", 0), one on its line within its extent but longer and drifting off beyond it (3),
/// one overlapping it 2-6 px off its line ("offset", 1), or nothing (2).
fn miss_kind(l: &[f64; 4], dets: &[[f64; 4]]) -> usize {
    let len = length(l);
    let (ux, uy) = ((l[2] - l[0]) / len, (l[3] - l[1]) / len);
    let mut kind = 2;
    for d in dets {
        let perp = |x: f64, y: f64| ((x - l[0]) * uy - (y - l[1]) * ux).abs();
        let t = |x: f64, y: f64| (x - l[0]) * ux + (y - l[1]) * uy;
        let (a, b) = (t(d[0], d[1]), t(d[2], d[3]));
        let overlap = a.max(b).min(len) - a.min(b).max(0.0);
        let off = perp(d[0], d[1]).max(perp(d[2], d[3]));
        if overlap > 0.0 && off <= line_tol_px() {
            return 0;
        }
        if overlap >= 0.5 * len.min(length(d)) && off <= 6.0 {
            // Signed offsets at d's ends, interpolated to the ends of the overlap: within the
            // tolerance there, d is on the line but longer than the label and drifts off beyond it.
            let sp = |x: f64, y: f64| (x - l[0]) * uy - (y - l[1]) * ux;
            let (pa, pb) = (sp(d[0], d[1]), sp(d[2], d[3]));
            let at = |tt: f64| pa + (pb - pa) * (tt - a) / (b - a);
            let (o0, o1) = (a.min(b).max(0.0), a.max(b).min(len));
            if at(o0).abs().max(at(o1).abs()) <= line_tol_px() {
                return 3;
            }
            kind = 1;
        }
    }
    kind
}

fn score(photo: &Photo, k_inv: &Matrix3<f64>, dets: &[[f64; 4]]) -> Score {
    let long: Vec<_> = photo
        .labels
        .iter()
        .filter(|l| length(l) >= MIN_LABEL_PX)
        .collect();
    Score {
        labels: long.len(),
        found: long
            .iter()
            .filter(|l| dets.iter().any(|d| matches(l, d)))
            .count(),
        segments: dets.len(),
        plumb: dets
            .iter()
            .filter(|d| plane_angle_deg(k_inv, &photo.up, d) <= PLANE_TOL_DEG)
            .count(),
    }
}

/// A uniformly random rotation (normalised Gaussian quaternion).
fn random_rotation(rng: &mut Rng) -> Matrix3<f64> {
    let q = nalgebra::Quaternion::new(rng.normal(), rng.normal(), rng.normal(), rng.normal());
    UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .into_inner()
}

/// Readings of every photo for the mount `r_ic` (`g = R_ic up_cam`, `theta = asin g_x`, `phi = asin g_y`);
/// `None` if the inclinometer would be tilted more than 60° in some photo (its reading cannot tell
/// `g_z` from `-g_z`).
fn readings_for(r_ic: &Matrix3<f64>, photos: &[Photo]) -> Option<Vec<Reading>> {
    photos
        .iter()
        .map(|p| {
            let g = r_ic * p.up;
            if g.z < 0.5 {
                return None;
            }
            Reading::new(
                g.x.clamp(-1.0, 1.0).asin().to_degrees(),
                g.y.clamp(-1.0, 1.0).asin().to_degrees(),
            )
            .ok()
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Draws `segs` into an RGB8 image, 2 px wide.
fn draw_segments(img: &mut Image, segs: &[[f64; 4]], colour: [u8; 3]) {
    let (w, h) = (img.width as i64, img.height as i64);
    for s in segs {
        let steps = (length(s) * 2.0).ceil().max(2.0) as usize;
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            let (x, y) = (s[0] + t * (s[2] - s[0]), s[1] + t * (s[3] - s[1]));
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (px, py) = (x.floor() as i64 + dx, y.floor() as i64 + dy);
                if px >= 0 && py >= 0 && px < w && py < h {
                    let i = ((py * w + px) * 3) as usize;
                    img.data[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    plumbline::backend::quiet_device_select();
    let dir = std::env::var("PLUMBLINE_YUD_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/yud-train")
        });
    let verbose = std::env::var("VERBOSE").is_ok_and(|v| v != "0");
    let mounts: usize = std::env::var("MOUNTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let listing = dir.join("yud.json");
    let text = std::fs::read_to_string(&listing).map_err(|e| {
        format!(
            "{}: {e} (set PLUMBLINE_YUD_DIR to the yud-train folder)",
            listing.display()
        )
    })?;
    let json: serde_json::Value = serde_json::from_str(&text)?;
    let num = |v: &serde_json::Value| v.as_f64().ok_or("yud.json: expected a number");
    let k = &json["K"];
    let camera = Camera::new(
        json["width"].as_u64().ok_or("yud.json: width")? as u32,
        json["height"].as_u64().ok_or("yud.json: height")? as u32,
        num(&k[0][0])?,
        num(&k[1][1])?,
        num(&k[0][2])?,
        num(&k[1][2])?,
        Distortion::None,
    )?;
    let k_inv = camera.k_inv();
    let mut photos = Vec::new();
    for im in json["images"].as_array().ok_or("yud.json: images")? {
        let name = im["name"].as_str().ok_or("yud.json: name")?.to_string();
        let u = &im["up_cam"];
        let up = Vector3::new(num(&u[0])?, num(&u[1])?, num(&u[2])?).normalize();
        let mut labels = Vec::new();
        for s in im["vertical_segments"]
            .as_array()
            .ok_or("yud.json: segments")?
        {
            labels.push([num(&s[0])?, num(&s[1])?, num(&s[2])?, num(&s[3])?]);
        }
        photos.push(Photo {
            path: dir.join("images").join(format!("{name}.jpg")),
            name,
            up,
            labels,
        });
    }

    let defaults = DetectOptions::default();
    let options = DetectOptions {
        min_length_px: env_f64("MIN_LENGTH", 30.0),
        weak_edge_fraction: env_f64("WEAK", defaults.weak_edge_fraction),
        max_flip_gap_rows: env_f64("FLIP_GAP", defaults.max_flip_gap_rows as f64) as usize,
        consensus_px: env_f64("CONSENSUS_PX", defaults.consensus_px),
        ..defaults
    };
    let mut det = Detector::new(camera, options.clone(), BackendChoice::Cpu)?;
    let (mut all_total, mut kept_total, mut true_total) =
        (Score::default(), Score::default(), Score::default());
    let mut detections: Vec<Detection> = Vec::new();
    let mut per_photo = Vec::new();
    let mut ms = 0.0;
    // Found / missed (by all found) labelled segments: contrast, length, tilt from the image vertical.
    let (mut found_c, mut missed_c, mut kinds) = (Vec::new(), Vec::new(), [0usize; 4]);
    let (mut found_len, mut missed_len, mut found_tilt, mut missed_tilt) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    if verbose {
        println!(
            "{:10} {:>6} | {:>5} {:>6} {:>6} | {:>5} {:>6} {:>6}",
            "photo", "labels", "all", "recall", "prec", "kept", "recall", "prec"
        );
    }
    for p in &photos {
        let img = read_image(&p.path)?;
        let t = std::time::Instant::now();
        let d = det.detect(&img, None)?;
        ms += t.elapsed().as_secs_f64() * 1e3;
        let all: Vec<[f64; 4]> = d.lines.iter().map(|l| l.raw).collect();
        let gray = plumbline::detect::to_gray8(&img);
        for l in p.labels.iter().filter(|l| length(l) >= MIN_LABEL_PX) {
            let c = contrast(&gray, l);
            let tilt = (l[2] - l[0]).abs().atan2((l[3] - l[1]).abs()).to_degrees();
            if all.iter().any(|d| matches(l, d)) {
                found_c.push(c);
                found_len.push(length(l));
                found_tilt.push(tilt);
            } else {
                missed_c.push(c);
                missed_len.push(length(l));
                missed_tilt.push(tilt);
                let kind = miss_kind(l, &all);
                kinds[kind] += 1;
                if kind == 1 && std::env::var("MISSED").is_ok() {
                    println!("  offset miss {} {:?}", p.name, l.map(|v| v.round()));
                }
            }
        }
        let (sa, sk) = (score(p, &k_inv, &all), score(p, &k_inv, &d.plumb_lines()));
        if verbose {
            println!(
                "{:10} {:6} | {:5} {:6.3} {:6.3} | {:5} {:6.3} {:6.3}",
                p.name,
                sa.labels,
                sa.segments,
                sa.recall(),
                sa.precision(),
                sk.segments,
                sk.recall(),
                sk.precision()
            );
        }
        let truly: Vec<[f64; 4]> = all
            .iter()
            .filter(|d| plane_angle_deg(&k_inv, &p.up, d) <= PLANE_TOL_DEG)
            .copied()
            .collect();
        true_total.add(&score(p, &k_inv, &truly));
        all_total.add(&sa);
        kept_total.add(&sk);
        per_photo.push(sk);
        detections.push(d);
    }
    println!(
        "{} photos, {} labelled vertical segments >= {MIN_LABEL_PX} px; detection {:.1} ms/photo (CPU)",
        photos.len(),
        all_total.labels,
        ms / photos.len() as f64
    );
    for (what, s) in [
        ("plumbline (all found)", all_total),
        ("plumbline (kept as plumb)", kept_total),
        ("plumbline (true-vertical)", true_total),
    ] {
        println!(
            "{what:26} recall {:.3} ({}/{})  precision {:.3} ({}/{})  segments {}",
            s.recall(),
            s.found,
            s.labels,
            s.precision(),
            s.plumb,
            s.segments,
            s.segments
        );
    }

    let share = |v: &[f64], f: &dyn Fn(f64) -> bool| {
        v.iter().filter(|&&x| f(x)).count() as f64 / v.len().max(1) as f64
    };
    println!(
        "missed (by all found) {}: fragmented {} / on the line but longer, drifting off beyond the label {} / offset 2-6 px {} / nothing near {}",
        missed_c.len(),
        kinds[0],
        kinds[3],
        kinds[1],
        kinds[2]
    );
    println!(
        "median contrast across the line (gray levels): found {:.1}, missed {:.1}; share below 20: found {:.2}, missed {:.2}",
        median(&mut found_c.clone()),
        median(&mut missed_c.clone()),
        share(&found_c, &|c| c < 20.0),
        share(&missed_c, &|c| c < 20.0)
    );
    println!(
        "median length: found {:.0} px, missed {:.0} px; median tilt from image vertical: found {:.1}°, missed {:.1}°; share tilted > 10°: found {:.2}, missed {:.2}",
        median(&mut found_len.clone()),
        median(&mut missed_len.clone()),
        median(&mut found_tilt.clone()),
        median(&mut missed_tilt.clone()),
        share(&found_tilt, &|t| t > 10.0),
        share(&missed_tilt, &|t| t > 10.0)
    );

    if let Ok(out) = std::env::var("OVERLAYS") {
        let mut order: Vec<usize> = (0..photos.len()).collect();
        order.sort_by(|&a, &b| per_photo[a].recall().total_cmp(&per_photo[b].recall()));
        let named = std::env::var("OVERLAY_PHOTOS").unwrap_or_default();
        let extra = (0..photos.len()).filter(|&i| named.split(',').any(|n| n == photos[i].name));
        let chosen: Vec<usize> = order.iter().take(3).copied().chain(extra).collect();
        for &i in &chosen {
            let p = &photos[i];
            let img = read_image(&p.path)?;
            let mut ov = draw_overlay(&img, &camera, &detections[i]);
            let all: Vec<[f64; 4]> = detections[i].lines.iter().map(|l| l.raw).collect();
            let missed: Vec<[f64; 4]> = p
                .labels
                .iter()
                .filter(|l| length(l) >= MIN_LABEL_PX && !all.iter().any(|d| matches(l, d)))
                .copied()
                .collect();
            draw_segments(&mut ov, &missed, [60, 120, 255]);
            let path = PathBuf::from(&out).join(format!("yud_{}.png", p.name));
            write_image(&ov, &path)?;
            println!(
                "overlay {} (kept recall {:.3}, {} missed by all found)",
                path.display(),
                per_photo[i].recall(),
                missed.len()
            );
        }
    }

    // Calibration against seeded random mounts.
    let solver = SolverOptions::default();
    let files: Vec<PathBuf> = photos.iter().map(|p| p.path.clone()).collect();
    let mut rng = Rng::new(2008);
    let mut errors: [Vec<f64>; 3] = Default::default();
    let mut m = 0;
    while m < mounts {
        let r_ic = random_rotation(&mut rng);
        let Some(readings) = readings_for(&r_ic, &photos) else {
            continue;
        };
        m += 1;
        let obs = |lines: &dyn Fn(usize) -> Vec<[f64; 4]>| -> Vec<ImageObservation> {
            photos
                .iter()
                .enumerate()
                .map(|(i, p)| ImageObservation {
                    name: p.name.clone(),
                    reading: readings[i],
                    lines: lines(i),
                })
                .collect()
        };
        let oracle = calibrate(&camera, &obs(&|i| photos[i].labels.clone()), &solver)?;
        let detected = calibrate(&camera, &obs(&|i| detections[i].plumb_lines()), &solver)?;
        let cli = calibrate_from_images(&mut det, &files, &readings, &solver, |_, _, _| {})?;
        let err = |r: &Matrix3<f64>| rotation_angle_between(r, &r_ic).to_degrees();
        let e = [
            err(&oracle.r_ic),
            err(&detected.r_ic),
            err(&cli.calibration.r_ic),
        ];
        println!(
            "mount {m}: error oracle {:.3}°  detected plumb {:.3}° ({} of {} lines used)  calibrate --images {:.3}° ({} of {} used)",
            e[0],
            e[1],
            detected.lines_used,
            detected.lines_total,
            e[2],
            cli.calibration.lines_used,
            cli.calibration.lines_total
        );
        for (v, x) in errors.iter_mut().zip(e) {
            v.push(x);
        }
    }
    for (what, v) in [
        "labelled segments (oracle)",
        "detected plumb segments (one round)",
        "calibrate --images (two rounds)",
    ]
    .iter()
    .zip(errors.iter_mut())
    {
        println!(
            "median error over {mounts} mounts, {what:36}: {:.3}°",
            median(v)
        );
    }
    Ok(())
}
