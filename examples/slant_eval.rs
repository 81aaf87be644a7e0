//! Issue 12's views: strongly pitched and rolled cameras (plumb lines slanting 5-15 degrees and
//! converging), 2048 x 1536 with `fx = 1500` px (even views) or the wide `fx = 0.75 * width` (odd views),
//! facades against a sky gradient that crosses their brightness, window columns. Detects on one backend
//! (`BACKEND=cpu|gpu|auto`, default cpu) in both vote spaces (rho-theta without a prediction, the pencil
//! through `predicted_vanishing_point`), D = 100 px (`D=`), and scores against the true segments at
//! least 15% longer than D. `VIEWS=n` (default 12); `DIAG=1` explains every missed line (peak votes
//! against the threshold, what the follower and the consensus made of it).
//!
//! `MODE=plain`: the plain test, six 300 px straight edges per image at slants 0, 1, 2, 3, 5,
//! 8 and 16 degrees (undistorted 1024 x 768 camera), D = 100 and D = 280: how many are found.
//!
//! `cargo run --release --example slant_eval`
use nalgebra::{Vector2, Vector3};
use plumbline::detect::gradient::edges_cpu;
use plumbline::detect::hough::{vote_cpu, HoughParams, VoteSpace};
use plumbline::detect::score::score_detection;
use plumbline::detect::segments::{peaks, segments_along, NormalLine};
use plumbline::detect::{predicted_vanishing_point, DetectOptions, Detection, Detector};
use plumbline::geometry::{Camera, Distortion};
use plumbline::image::{Image, PixelFormat};
use plumbline::render::FacadeScene;
use plumbline::synth::{self, Rng};
use plumbline::BackendChoice;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Res<()> {
    plumbline::backend::quiet_device_select();
    let backend: BackendChoice = std::env::var("BACKEND").unwrap_or("cpu".into()).parse()?;
    if std::env::var("MODE").is_ok_and(|m| m == "plain") {
        plain(backend)
    } else {
        views(backend)
    }
}

fn options(d: f64) -> DetectOptions {
    DetectOptions {
        min_length_px: d,
        ..DetectOptions::default()
    }
}

/// Angle of a raw-pixel line from the image vertical once undistorted, degrees.
fn slant_deg(camera: &Camera, l: &[f64; 4]) -> f64 {
    let a = camera.undistort_pixel(&Vector2::new(l[0], l[1]));
    let b = camera.undistort_pixel(&Vector2::new(l[2], l[3]));
    let d = b - a;
    let d = if d.y < 0.0 { -d } else { d };
    d.x.atan2(d.y).to_degrees()
}

fn length(camera: &Camera, l: &[f64; 4]) -> f64 {
    let a = camera.undistort_pixel(&Vector2::new(l[0], l[1]));
    let b = camera.undistort_pixel(&Vector2::new(l[2], l[3]));
    (b - a).norm()
}

/// Totals over views: [wanted, found, detected, matched] and the per-view median endpoint errors.
#[derive(Default)]
struct Tally {
    counts: [usize; 4],
    medians: Vec<f64>,
    causes: [usize; 5],
}

impl Tally {
    fn line(&self) -> String {
        let mut m = self.medians.clone();
        m.retain(|v| v.is_finite());
        m.sort_by(f64::total_cmp);
        let c = self.counts;
        format!(
            "recall {:.3} ({}/{}) precision {:.3} ({}/{}) median endpoint {:.3} px (median of views) | misses: votes {} follower {} consensus {} merged {} other {}",
            c[1] as f64 / c[0].max(1) as f64,
            c[1],
            c[0],
            c[3] as f64 / c[2].max(1) as f64,
            c[3],
            c[2],
            m.get(m.len() / 2).copied().unwrap_or(f64::NAN),
            self.causes[0],
            self.causes[1],
            self.causes[2],
            self.causes[3],
            self.causes[4],
        )
    }
}

fn views(backend: BackendChoice) -> Res<()> {
    let views: usize = env_or("VIEWS", 12);
    let d_min: f64 = env_or("D", 100.0);
    let diag = std::env::var("DIAG").is_ok();
    let r_ic = synth::system1_nominal_mount();
    let mut tallies: [Tally; 2] = Default::default();
    let mut detectors = [
        Detector::new(synth::slant_camera(false), options(d_min), backend)?,
        Detector::new(synth::slant_camera(true), options(d_min), backend)?,
    ];
    println!("engine: {}", detectors[0].engine_name());
    for v in 0..views {
        let wide = v % 2 == 1;
        let camera = synth::slant_camera(wide);
        let det = &mut detectors[wide as usize];
        let seed = 1200 + v as u64;
        let scene = FacadeScene::slanted_street(seed);
        let reading = synth::slanted_reading(seed)?;
        let t = std::time::Instant::now();
        let img = scene.render(&camera, &r_ic, &reading, PixelFormat::Gray8, seed)?;
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        if std::env::var("SAVE").is_ok() {
            plumbline::image::write_image(
                &img,
                std::path::Path::new(&format!("/tmp/slant{v}.png")),
            )?;
        }
        let truth = scene.plumb_lines(&camera, &r_ic, &reading, 5.0)?;
        let long: Vec<[f64; 4]> = truth
            .iter()
            .copied()
            .filter(|l| length(&camera, l) >= 1.15 * d_min)
            .collect();
        let slants: Vec<f64> = long.iter().map(|l| slant_deg(&camera, l).abs()).collect();
        let (smin, smax) = slants
            .iter()
            .fold((f64::INFINITY, 0.0f64), |a, &s| (a.0.min(s), a.1.max(s)));
        println!(
            "view {v} {} theta {:+.2} phi {:+.2} render {render_ms:.0} ms | truth {} (>= {:.0} px: {}) |slant| {smin:.1}-{smax:.1} deg",
            if wide { "wide  " } else { "normal" },
            reading.theta_deg,
            reading.phi_deg,
            truth.len(),
            1.15 * d_min,
            long.len()
        );
        for (mi, mode) in ["rho-theta", "pencil"].into_iter().enumerate() {
            let vp = (mi == 1)
                .then(|| predicted_vanishing_point(&camera, &r_ic, &reading))
                .transpose()?;
            let d = det.detect(&img, vp)?;
            let s = score_detection(&camera, &d.plumb_lines(), &truth, 1.15 * d_min);
            let tally = &mut tallies[mi];
            for (a, b) in tally.counts.iter_mut().zip(s.counts) {
                *a += b;
            }
            tally.medians.push(s.median_endpoint_px);
            println!(
                "  {mode:9} found {}/{} det {} ok {} (all {}) | recall {:.3} precision {:.3} endpoint {:.3} px | {:.0}/{:.0}/{:.0} ms",
                s.counts[1], s.counts[0], s.counts[2], s.counts[3], d.lines.len(), s.recall, s.precision,
                s.median_endpoint_px, d.times.gray_ms, d.times.vote_ms, d.times.segments_ms
            );
            for tl in &long {
                let one = score_detection(&camera, &d.plumb_lines(), &[*tl], 0.0);
                if one.counts[1] == 1 {
                    continue;
                }
                let why = diagnose(det, &img, &d, tl, vp)?;
                tally.causes[why.cause as usize] += 1;
                if diag {
                    println!(
                        "    missed {:?} len {:.0} slant {:+.1} | {} | gaps to collinear true segments {:?} px",
                        tl.map(f64::round),
                        length(&camera, tl),
                        slant_deg(&camera, tl),
                        why.text,
                        collinear_gaps(&camera, tl, &truth)
                    );
                }
            }
        }
    }
    let name = std::env::var("BACKEND").unwrap_or("cpu".into());
    for (mi, mode) in ["rho-theta", "pencil"].into_iter().enumerate() {
        println!("overall {name} {mode:9} {}", tallies[mi].line());
    }
    Ok(())
}

/// Gaps (undistorted pixels) between the true line `l` and the other true segments on its line.
fn collinear_gaps(camera: &Camera, l: &[f64; 4], truth: &[[f64; 4]]) -> Vec<f64> {
    let und = |l: &[f64; 4]| {
        (
            camera.undistort_pixel(&Vector2::new(l[0], l[1])),
            camera.undistort_pixel(&Vector2::new(l[2], l[3])),
        )
    };
    let (a, b) = und(l);
    let dir = (b - a).normalize();
    let n = Vector2::new(dir.y, -dir.x);
    let (s0, s1) = (0.0, (b - a).norm());
    let mut gaps: Vec<f64> = truth
        .iter()
        .filter(|t| *t != l)
        .map(und)
        .filter(|(p, q)| n.dot(&(p - a)).abs() < 0.5 && n.dot(&(q - a)).abs() < 0.5)
        .map(|(p, q)| {
            let (t0, t1) = (dir.dot(&(p - a)), dir.dot(&(q - a)));
            let (lo, hi) = (t0.min(t1), t0.max(t1));
            (lo - s1).max(s0 - hi).max(0.0).round()
        })
        .collect();
    gaps.sort_by(f64::total_cmp);
    gaps
}

/// Why a true line was missed.
#[derive(Clone, Copy)]
enum Cause {
    /// No accumulator peak of at least `min_votes` on it.
    Votes = 0,
    /// A peak, but no followed segment covering half of it.
    Follower = 1,
    /// Detected but not kept as plumb by the consensus.
    Consensus = 2,
    /// The follower bridged the gap to collinear neighbours: one segment much longer than the line.
    Merged = 3,
    /// Segments along its peak but lost later (dedupe, border, peak cap).
    Other = 4,
}

struct Diagnosis {
    /// Most votes in the cells on the true line.
    peak_votes: u32,
    cause: Cause,
    text: String,
}

/// Re-runs the CPU edges and votes on the detector's undistorted frame and follows a missed true line
/// (raw endpoints) through the pipeline.
fn diagnose(
    det: &mut Detector,
    img: &Image,
    d: &Detection,
    truth: &[f64; 4],
    vp: Option<Vector3<f64>>,
) -> Res<Diagnosis> {
    let camera = *det.camera();
    let o = det.options().clone();
    let canvas = *det.canvas();
    let frame = det.undistort(img)?.clone();
    let (w, h) = (frame.width, frame.height);
    let to_canvas = |x: f64, y: f64| {
        let u = camera.undistort_pixel(&Vector2::new(x, y));
        let p = canvas * Vector3::new(u.x, u.y, 1.0);
        Vector2::new(p.x / p.z, p.y / p.z)
    };
    let (a, b) = (to_canvas(truth[0], truth[1]), to_canvas(truth[2], truth[3]));
    let dir = (b - a).normalize();
    let mut n = Vector2::new(dir.y, -dir.x);
    if n.x < 0.0 {
        n = -n;
    }
    let line = NormalLine { n, c: n.dot(&a) };
    let space = match vp.map(|v| canvas * v) {
        Some(v) => VoteSpace::pencil(w, h, [v.x, v.y, v.z], o.pencil_bin_px as f32),
        None => VoteSpace::rho_theta(
            w,
            h,
            o.band_deg.to_radians() as f32,
            o.theta_step_deg.to_radians() as f32,
            o.rho_step_px as f32,
        ),
    };
    let gate = o.gate();
    let params = HoughParams::new(&space, &gate, w, h);
    let table = space.theta_table();
    let edges = edges_cpu(&frame.data, w as usize, h as usize, &params);
    let acc = vote_cpu(&edges, &frame.data, &params, &table, space.cells());
    let min_votes = (o.min_length_px * o.peak_vote_fraction).max(2.0) as u32;
    // Edge pixels on the line (within 1.5 px, inside its span) and those whose gradient is within
    // the gate of the line's normal.
    let (lo, hi) = (a.y.min(b.y), a.y.max(b.y));
    let (mut on, mut gated) = (0usize, 0usize);
    for e in &edges {
        let (x, y) = ((e[0] & 0xffff) as f64, (e[0] >> 16) as f64);
        let p = Vector2::new(x, y);
        if y < lo || y > hi || line.distance(&p).abs() > 1.5 {
            continue;
        }
        on += 1;
        let v = plumbline::detect::gradient::unpack_edge(e[1]);
        let (gx, gy) = (v.gx, v.gy);
        let g = Vector2::new(gx as f64, gy as f64);
        if (g.dot(&n).abs() / g.norm()).acos() <= o.gate_deg.to_radians() {
            gated += 1;
        }
    }
    // Best accumulator cell on the line: the cell of the true line and its neighbours.
    let peak_on_line = match &space {
        VoteSpace::RhoTheta {
            theta_min,
            theta_step,
            thetas,
            rho_min,
            rho_step,
            rhos,
            centre,
        } => {
            let theta = n.y.atan2(n.x);
            let rho = line.c - n.x * centre.0 as f64 - n.y * centre.1 as f64;
            let t0 = ((theta - *theta_min as f64) / *theta_step as f64).round() as i64;
            let r0 = ((rho - *rho_min as f64) / *rho_step as f64).floor() as i64;
            let mut best = 0u32;
            for t in t0 - 2..=t0 + 2 {
                for r in r0 - 1..=r0 + 1 {
                    if t >= 0 && r >= 0 && t < *thetas as i64 && r < *rhos as i64 {
                        best = best.max(acc[(t * *rhos as i64 + r) as usize]);
                    }
                }
            }
            best
        }
        VoteSpace::Pencil {
            y_ref,
            x_min,
            bin_px,
            bins,
            ..
        } => {
            let x = line.x_at(*y_ref as f64);
            let b0 = ((x - *x_min as f64) / *bin_px as f64).floor() as i64;
            (b0 - 2..=b0 + 2)
                .filter(|b| *b >= 0 && *b < *bins as i64)
                .map(|b| acc[b as usize])
                .max()
                .unwrap_or(0)
        }
    };
    let rows = (hi - lo).round();
    let mut text = format!(
        "rows {rows:.0} edge px on line {on} within gate {gated} | peak votes {peak_on_line} vs min_votes {min_votes}"
    );
    let near = |l: &NormalLine| l.distance(&a).abs() <= 2.0 && l.distance(&b).abs() <= 2.0;
    let found = peaks(&space, &acc, min_votes);
    let Some(peak) = found.iter().find(|p| near(&p.line)) else {
        text.push_str(" | no peak");
        return Ok(Diagnosis {
            peak_votes: peak_on_line,
            cause: Cause::Votes,
            text,
        });
    };
    let rank = found.iter().position(|p| p == peak).unwrap_or(0);
    let so = o.segment_options();
    let segs = segments_along(&frame.data, w as usize, h as usize, &peak.line, &so);
    let covering: Vec<f64> = segs
        .iter()
        .filter(|s| {
            near(&s.line) || (line.distance(&s.a).abs() < 2.0 && line.distance(&s.b).abs() < 2.0)
        })
        .map(|s| s.length())
        .collect();
    text.push_str(&format!(
        " | peak {} votes (rank {rank}/{}), follower: {} segments, on line {:?} px",
        peak.votes,
        found.len(),
        segs.len(),
        covering.iter().map(|l| l.round()).collect::<Vec<_>>()
    ));
    if covering.iter().sum::<f64>() < 0.5 * (b - a).norm() {
        return Ok(Diagnosis {
            peak_votes: peak_on_line,
            cause: Cause::Follower,
            text,
        });
    }
    let all: Vec<[f64; 4]> = d.lines.iter().map(|l| l.raw).collect();
    if score_detection(&camera, &all, &[*truth], 0.0).counts[1] == 1 {
        text.push_str(" | detected, rejected by the consensus");
        return Ok(Diagnosis {
            peak_votes: peak_on_line,
            cause: Cause::Consensus,
            text,
        });
    }
    let len = (b - a).norm();
    if let Some(m) = covering.iter().copied().find(|&l| l > 1.5 * len) {
        text.push_str(&format!(
            " | merged by the follower across the gaps into one {m:.0} px segment (max_gap_rows {})",
            o.max_gap_rows
        ));
        return Ok(Diagnosis {
            peak_votes: peak_on_line,
            cause: Cause::Merged,
            text,
        });
    }
    text.push_str(" | lost after the follower");
    Ok(Diagnosis {
        peak_votes: peak_on_line,
        cause: Cause::Other,
        text,
    })
}

/// Slants of the plain test, degrees.
const PLAIN_SLANTS: [f64; 7] = [0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 16.0];

/// Six parallel 300 px edges at `slant` degrees from the vertical, alternately dark-to-bright and
/// bright-to-dark, on mid gray (at `PHASE=` px, default 0, right of half-pixel positions, where the
/// upright edges' maxima along x tie between two pixels); 4 x 4 supersampled, 0.7 px blur, noise 2 levels. Returns the frame and
/// the edges' endpoints.
fn plain_frame(camera: &Camera, slant: f64, seed: u64) -> (Image, Vec<[f64; 4]>) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let s = slant.to_radians();
    let dir = Vector2::new(s.sin(), s.cos());
    let nrm = Vector2::new(s.cos(), -s.sin());
    let centre = Vector2::new(
        0.5 * (w as f64 - 1.0) + env_or("PHASE", 0.0),
        0.5 * (h as f64 - 1.0),
    );
    let xs: Vec<Vector2<f64>> = (0..6)
        .map(|i| centre + nrm * ((i as f64 - 2.5) * 130.0))
        .collect();
    let shade = |p: Vector2<f64>| {
        if (p - centre).dot(&dir).abs() > 150.0 {
            return 0.5;
        }
        let k = xs.iter().filter(|c| (p - *c).dot(&nrm) > 0.0).count();
        if k % 2 == 0 {
            0.25
        } else {
            0.75
        }
    };
    let n = 4;
    let mut plane = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    acc += shade(Vector2::new(
                        x as f64 - 0.5 + (sx as f64 + 0.5) / n as f64,
                        y as f64 - 0.5 + (sy as f64 + 0.5) / n as f64,
                    ));
                }
            }
            plane[y * w + x] = acc / (n * n) as f64;
        }
    }
    plumbline::filter::gaussian_blur(&mut plane, w, h, 0.7);
    let mut img = Image::new(camera.width, camera.height, PixelFormat::Gray8);
    let mut rng = Rng::new(seed);
    for (o, v) in img.data.iter_mut().zip(&plane) {
        *o = (v * 255.0 + 2.0 * rng.normal()).round().clamp(0.0, 255.0) as u8;
    }
    let truth = xs
        .iter()
        .map(|c| {
            let (p, q) = (c - dir * 150.0, c + dir * 150.0);
            [p.x, p.y, q.x, q.y]
        })
        .collect();
    (img, truth)
}

fn plain(backend: BackendChoice) -> Res<()> {
    let camera = Camera::new(1024, 768, 1100.0, 1100.0, 511.5, 383.5, Distortion::None)?;
    let diag = std::env::var("DIAG").is_ok();
    let name = std::env::var("BACKEND").unwrap_or("cpu".into());
    for d_min in [100.0, 280.0] {
        let mut det = Detector::new(camera, options(d_min), backend)?;
        println!("engine: {}", det.engine_name());
        for slant in PLAIN_SLANTS {
            let (img, truth) = plain_frame(&camera, slant, slant as u64);
            let s = slant.to_radians();
            let vp = Vector3::new(s.sin(), s.cos(), 0.0);
            let mut line = format!("plain {name} D {d_min:.0} slant {slant:4.1}:");
            for (mode, pred) in [("rho-theta", None), ("pencil", Some(vp))] {
                let d = det.detect(&img, pred)?;
                let all: Vec<[f64; 4]> = d.lines.iter().map(|l| l.raw).collect();
                let any = score_detection(&camera, &all, &truth, 0.0).counts[1];
                let kept = score_detection(&camera, &d.plumb_lines(), &truth, 0.0).counts[1];
                let mut votes = Vec::new();
                let mut missed = String::new();
                for tl in &truth {
                    let why = diagnose(&mut det, &img, &d, tl, pred)?;
                    votes.push(why.peak_votes);
                    if diag
                        && score_detection(&camera, &d.plumb_lines(), &[*tl], 0.0).counts[1] == 0
                    {
                        missed.push_str(&format!("\n    {mode} missed: {}", why.text));
                    }
                }
                let min_votes = (d_min * det.options().peak_vote_fraction) as u32;
                line.push_str(&format!(
                    " {mode} found {any}/6 kept {kept}/6 (peak votes {votes:?} vs {min_votes});{missed}"
                ));
            }
            println!("{line}");
        }
    }
    Ok(())
}
