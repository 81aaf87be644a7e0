//! `plumbline simulate`: the perturbation experiment of the paper's Algorithm 2 (section 5.4.1).
//!
//! Groups of views are taken from the observations' views with plumb lines (group `i` uses views
//! `i*m .. i*m + m`, wrapping; `m` may not exceed their number); for every noise repetition of a
//! group, Gaussian noise (sigma px, default 1) is added to every endpoint coordinate of the group's
//! lines and `R_ic` is calibrated from them and decomposed into Z-Y-X Euler angles. Per group: the mean and the standard deviation of the angles over the
//! repetitions (Table 5 (a) and (b), with the average standard deviation), and every repetition's
//! angles against the experiment index (Figure 11).
//!
//! Reading of the pseudocode: step (IV) calibrates once per group and repetition, since Table 5 gives a
//! standard deviation per group, which needs several estimates per group.
//!
//! Angles are averaged on the circle (a yaw of 177° and one of -179° average to 179°, not -1°), and
//! a repetition that lands on the mounting's half-turn twin (more than [`TWIN_SPLIT_DEG`] from the
//! true mounting, or, without one, from most of the group's calibrations) is set aside as a failure
//! naming its angle: averaged in, one such twin made a yaw deviation of 205°. A group none of whose
//! repetitions calibrated shows as `n/a` in the tables (and `null` in `report.json`), never as 0.

use std::fmt::Write as _;
use std::path::PathBuf;

use nalgebra::Matrix3;
use serde_json::json;

use super::plot;
use super::report_dir::{ReportDir, REPORT_JSON};
use crate::backend::Backend;
use crate::detect::{DetectOptions, Detector};
use crate::error::{Error, Result};
use crate::geometry::rotation::{rotation_angle_between, EulerZyx};
use crate::geometry::Camera;
use crate::image::PixelFormat;
use crate::io;
use crate::render::FacadeScene;
use crate::solve::{calibrate, ImageObservation, SolverOptions};
use crate::synth::Rng;

/// The experiment's size and noise.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulateOptions {
    /// Groups (the paper: 5).
    pub groups: usize,
    /// Views per group (the paper: 5).
    pub images_per_group: usize,
    /// Noise repetitions per group (the paper: 10).
    pub repetitions: usize,
    /// Standard deviation of the endpoint noise, pixels (the paper: 1).
    pub noise_px: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for SimulateOptions {
    fn default() -> Self {
        SimulateOptions {
            groups: 5,
            images_per_group: 5,
            repetitions: 10,
            noise_px: 1.0,
            seed: 2018,
        }
    }
}

impl SimulateOptions {
    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        for (field, what, v) in [
            ("groups", "the number of groups", self.groups),
            (
                "images_per_group",
                "the number of views per group",
                self.images_per_group,
            ),
            ("repetitions", "the number of repetitions", self.repetitions),
        ] {
            if v == 0 {
                return Err(Error::setting(
                    field,
                    format!("{what} must be at least 1, got 0"),
                ));
            }
        }
        if self.repetitions < MIN_REPETITIONS {
            return Err(Error::setting(
                "repetitions",
                format!(
                    "the number of repetitions must be at least {MIN_REPETITIONS} (a standard \
                     deviation needs two), got {}",
                    self.repetitions
                ),
            ));
        }
        if !(self.noise_px.is_finite() && self.noise_px >= 0.0) {
            return Err(Error::setting(
                "noise_px",
                format!("endpoint noise must be >= 0 pixels, got {}", self.noise_px),
            ));
        }
        Ok(())
    }
}

/// Fewest noise repetitions per group: one calibration has no spread.
pub const MIN_REPETITIONS: usize = 2;

/// One group's results.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupResult {
    /// Names of the group's views.
    pub images: Vec<String>,
    /// Euler angles (yaw, pitch, roll), degrees, per successful repetition.
    pub euler_deg: Vec<[f64; 3]>,
    /// Their circular mean, degrees (NaN where no repetition calibrated).
    pub mean_deg: [f64; 3],
    /// Standard deviation (n - 1) about that mean, degrees (NaN where none calibrated).
    pub std_deg: [f64; 3],
    /// Repetitions whose calibration failed or landed on the half-turn twin, with the reason.
    pub failures: Vec<String>,
}

/// The experiment's results.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulation {
    /// Settings used.
    pub options: SimulateOptions,
    /// Per group.
    pub groups: Vec<GroupResult>,
    /// Average of the groups' standard deviations (Table 5 (b), "AVE"), degrees.
    pub average_std_deg: [f64; 3],
    /// The true `R_ic`, when known (rendered scenes), and the Euler angles of it, degrees.
    pub truth: Option<(Matrix3<f64>, [f64; 3])>,
    /// Largest angle between a repetition's `R_ic` and the truth, degrees (when known).
    pub worst_error_deg: Option<f64>,
    /// Seconds the experiment took.
    pub seconds: f64,
}

/// A calibration more than this far from the reference mounting (the truth, or the group's
/// consensus) is taken for its half-turn twin, degrees.
pub const TWIN_SPLIT_DEG: f64 = 90.0;

/// `a - b` wrapped into [-180, 180), degrees.
fn wrapped(a: f64, b: f64) -> f64 {
    (a - b + 180.0).rem_euclid(360.0) - 180.0
}

/// Circular mean and standard deviation (n - 1) of each angle, degrees: the mean's direction is the
/// mean of the unit vectors, and the deviations are taken from it wrapped into [-180, 180). NaN for
/// no values; a deviation of 0 for one.
fn mean_std(values: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let n = values.len() as f64;
    if values.is_empty() {
        return ([f64::NAN; 3], [f64::NAN; 3]);
    }
    let mut mean = [0.0; 3];
    let mut std = [0.0; 3];
    for a in 0..3 {
        let (sin, cos) = values.iter().fold((0.0, 0.0), |(s, c), v| {
            let r = v[a].to_radians();
            (s + r.sin(), c + r.cos())
        });
        mean[a] = sin.atan2(cos).to_degrees();
        // One value has no sample spread: NaN (n/a), never 0.
        std[a] = if values.len() > 1 {
            let ss: f64 = values.iter().map(|v| wrapped(v[a], mean[a]).powi(2)).sum();
            (ss / (n - 1.0)).sqrt()
        } else {
            f64::NAN
        };
    }
    (mean, std)
}

/// A repetition's index and its calibrated `R_ic`.
type Repetition = (usize, Matrix3<f64>);

/// The repetitions of `found` (repetition index, `R_ic`) that lie on the reference mounting, and a
/// failure line for each that lies on its half-turn twin: the reference is `truth` when known, or
/// else the calibration with the most others within [`TWIN_SPLIT_DEG`] of it.
fn split_twins(
    found: Vec<Repetition>,
    truth: Option<Matrix3<f64>>,
) -> (Vec<Repetition>, Vec<(usize, String)>) {
    let near = |a: &Matrix3<f64>, b: &Matrix3<f64>| {
        rotation_angle_between(a, b).to_degrees() <= TWIN_SPLIT_DEG
    };
    let (reference, what) = match truth {
        Some(t) => (t, "the true mounting"),
        None => match found
            .iter()
            .max_by_key(|(_, r)| found.iter().filter(|(_, o)| near(r, o)).count())
        {
            Some((_, r)) => (*r, "the group's other calibrations"),
            None => return (found, Vec::new()),
        },
    };
    let (kept, twins): (Vec<_>, Vec<_>) = found.into_iter().partition(|(_, r)| near(r, &reference));
    let lines = twins
        .iter()
        .map(|(k, r)| {
            let line = format!(
                "repetition {}: a mounting {:.1}° from {what} (its half-turn twin): these views do \
                 not tell the two apart",
                k + 1,
                rotation_angle_between(r, &reference).to_degrees()
            );
            (*k, line)
        })
        .collect();
    (kept, lines)
}

/// Runs the experiment on `views` (their lines are the noise-free base). `progress(done, total)` is
/// called after each calibration.
pub fn simulate(
    camera: &Camera,
    views: &[ImageObservation],
    truth: Option<Matrix3<f64>>,
    options: &SimulateOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<Simulation> {
    options.validate()?;
    // A view without lines adds nothing to a calibration: groups are made of the others.
    let views: Vec<&ImageObservation> = views.iter().filter(|v| !v.lines.is_empty()).collect();
    if views.len() < 2 {
        return Err(Error::Degenerate(format!(
            "the perturbation experiment needs at least 2 views with plumb lines, got {}",
            views.len()
        )));
    }
    let m = options.images_per_group;
    if m > views.len() {
        return Err(Error::setting(
            "images_per_group",
            format!(
                "the number of views per group ({m}) exceeds the {} views with plumb lines in the \
                 observations",
                views.len()
            ),
        ));
    }
    let start = std::time::Instant::now();
    let total = options.groups * options.repetitions;
    let mut groups = Vec::new();
    let mut worst: Option<f64> = None;
    for g in 0..options.groups {
        let members: Vec<&ImageObservation> =
            (0..m).map(|j| views[(g * m + j) % views.len()]).collect();
        let mut found = Vec::new();
        let mut failures = Vec::new();
        for k in 0..options.repetitions {
            let mut rng =
                Rng::new(options.seed ^ ((g as u64) << 32) ^ (k as u64).wrapping_mul(0x9E37_79B9));
            let noisy: Vec<ImageObservation> = members
                .iter()
                .map(|v| ImageObservation {
                    name: v.name.clone(),
                    reading: v.reading,
                    lines: v
                        .lines
                        .iter()
                        .map(|l| {
                            // Noisy endpoints stay inside the image (the solver refuses others).
                            let mut n = l.map(|c| c + options.noise_px * rng.normal());
                            for (i, c) in n.iter_mut().enumerate() {
                                let side = if i % 2 == 0 {
                                    camera.width
                                } else {
                                    camera.height
                                };
                                *c = c.clamp(-0.5, side as f64 - 0.5);
                            }
                            n
                        })
                        .collect(),
                })
                .collect();
            match calibrate(camera, &noisy, &SolverOptions::default()) {
                Ok(cal) => found.push((k, cal.r_ic)),
                Err(e) => failures.push((k, format!("repetition {}: {e}", k + 1))),
            }
            progress(g * options.repetitions + k + 1, total);
        }
        let (kept, twins) = split_twins(found, truth);
        let mut euler = Vec::new();
        for (_, r_ic) in &kept {
            let e = EulerZyx::from_matrix(r_ic).as_vector().map(f64::to_degrees);
            euler.push([e.x, e.y, e.z]);
            if let Some(t) = truth {
                let err = rotation_angle_between(r_ic, &t).to_degrees();
                worst = Some(worst.map_or(err, |w: f64| w.max(err)));
            }
        }
        // Failures in repetition order, twins among them.
        failures.extend(twins);
        failures.sort_by_key(|(k, _)| *k);
        let failures: Vec<String> = failures.into_iter().map(|(_, f)| f).collect();
        let (mean_deg, std_deg) = mean_std(&euler);
        groups.push(GroupResult {
            images: members.iter().map(|v| v.name.clone()).collect(),
            euler_deg: euler,
            mean_deg,
            std_deg,
            failures,
        });
    }
    let ok: Vec<&GroupResult> = groups.iter().filter(|g| g.euler_deg.len() > 1).collect();
    if ok.is_empty() {
        return Err(Error::Degenerate(format!(
            "no group could be calibrated in two or more repetitions (a standard deviation needs \
             two); first failure: {}",
            groups
                .iter()
                .flat_map(|g| g.failures.first())
                .next()
                .map(String::as_str)
                .unwrap_or("none")
        )));
    }
    let average_std_deg: [f64; 3] =
        std::array::from_fn(|a| ok.iter().map(|g| g.std_deg[a]).sum::<f64>() / ok.len() as f64);
    Ok(Simulation {
        options: options.clone(),
        groups,
        average_std_deg,
        truth: truth.map(|t| {
            let e = EulerZyx::from_matrix(&t).as_vector().map(f64::to_degrees);
            (t, [e.x, e.y, e.z])
        }),
        worst_error_deg: worst,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A table cell of group `g`: `value` to four places, `n/a` where no repetition calibrated (or,
/// for a standard deviation, only one did).
fn cell(g: &GroupResult, value: f64) -> String {
    if g.euler_deg.is_empty() || !value.is_finite() {
        "n/a".to_string()
    } else {
        format!("{value:.4}")
    }
}

impl Simulation {
    /// Groups that calibrated in fewer than two repetitions (no spread: left out of the average).
    pub fn failed_groups(&self) -> usize {
        self.groups.iter().filter(|g| g.euler_deg.len() < 2).count()
    }
}

/// The paper's Table 5 (b) average standard deviations, degrees (yaw, pitch, roll).
pub const PAPER_TABLE5_AVE_STD: [f64; 3] = [0.9276, 0.4029, 1.0732];

/// Figure 11: each repetition's yaw, pitch and roll, group after group, into `fig`.
fn write_figure11(fig: &std::path::Path, sim: &Simulation) -> Result<()> {
    let axes = ["Yaw", "Pitch", "Roll"];
    let mut panels = Vec::new();
    for (a, name) in axes.iter().enumerate() {
        let mut series = Vec::new();
        let mut x = 0.0;
        for (gi, g) in sim.groups.iter().enumerate() {
            let pts: Vec<(f64, f64)> = g
                .euler_deg
                .iter()
                .map(|e| {
                    x += 1.0;
                    // Beside the group's circular mean: a yaw near ±180° plots as one cluster,
                    // not two at the figure's edges.
                    (x, g.mean_deg[a] + wrapped(e[a], g.mean_deg[a]))
                })
                .collect();
            series.push((format!("group {}", gi + 1), pts));
        }
        panels.push((
            format!(
                "Figure 11 ({}) {name} of each experiment",
                ['a', 'b', 'c'][a]
            ),
            format!("{name} (deg)"),
            series,
        ));
    }
    plot::panels(
        fig,
        "experiment (group-major, one per noise repetition)",
        &panels,
    )?;
    Ok(())
}

/// Writes `report.md`, `report.json` and `figure11_euler.png` into the report folder `dir` (opened
/// with [`ReportDir::open`] for `"simulate"` before the simulation); `source` says where the views
/// came from. Returns the files written.
pub fn write_simulation_report(
    mut dir: ReportDir,
    sim: &Simulation,
    source: &str,
) -> Result<Vec<PathBuf>> {
    dir.create("")?;
    let fig = dir.file("figure11_euler.png")?;
    write_figure11(&fig, sim)?;

    let o = &sim.options;
    let mut t = String::new();
    let _ = writeln!(t, "# Perturbation experiment (Algorithm 2)\n");
    let _ = writeln!(
        t,
        "{source}. {} groups x {} views x {} noise repetitions, Gaussian endpoint noise sigma = {} px, seed {}; \
         calibrations {:.1} s.\n",
        o.groups, o.images_per_group, o.repetitions, o.noise_px, o.seed, sim.seconds
    );
    if let Some((_, e)) = sim.truth {
        let _ = writeln!(
            t,
            "True `R_ic` as Z-Y-X Euler angles: yaw {:.4}°, pitch {:.4}°, roll {:.4}°; the worst repetition is {:.4}° \
             from it.\n",
            e[0],
            e[1],
            e[2],
            sim.worst_error_deg.unwrap_or(f64::NAN)
        );
    }
    let _ = writeln!(t, "## Table 5 (a): mean of the Euler angles (°)\n");
    let _ = writeln!(t, "| No. | Yaw | Pitch | Roll | views |");
    let _ = writeln!(t, "|---|---|---|---|---|");
    for (i, g) in sim.groups.iter().enumerate() {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} |",
            i + 1,
            cell(g, g.mean_deg[0]),
            cell(g, g.mean_deg[1]),
            cell(g, g.mean_deg[2]),
            g.images.join(", ")
        );
    }
    let _ = writeln!(
        t,
        "\n## Table 5 (b): standard deviation of the Euler angles (°)\n"
    );
    let _ = writeln!(t, "| No. | Yaw | Pitch | Roll |");
    let _ = writeln!(t, "|---|---|---|---|");
    for (i, g) in sim.groups.iter().enumerate() {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} |",
            i + 1,
            cell(g, g.std_deg[0]),
            cell(g, g.std_deg[1]),
            cell(g, g.std_deg[2])
        );
    }

    let a = sim.average_std_deg;
    let _ = writeln!(t, "| AVE | {:.4} | {:.4} | {:.4} |", a[0], a[1], a[2]);
    let p = PAPER_TABLE5_AVE_STD;
    let _ = writeln!(
        t,
        "| paper's AVE (Table 5 (b)) | {:.4} | {:.4} | {:.4} |\n",
        p[0], p[1], p[2]
    );
    let failed = sim.failed_groups();
    if failed > 0 {
        let _ = writeln!(
            t,
            "{failed} of {} groups calibrated in fewer than two repetitions (n/a): the average \
             is over the others.\n",
            sim.groups.len()
        );
    }
    let failures: Vec<&String> = sim.groups.iter().flat_map(|g| &g.failures).collect();
    if !failures.is_empty() {
        let _ = writeln!(t, "Failed calibrations ({}):\n", failures.len());
        for f in failures {
            let _ = writeln!(t, "- {f}");
        }
        let _ = writeln!(t);
    }
    let _ = writeln!(
        t,
        "## Figure 11: Euler angles of each experiment\n\n![Figure 11](figure11_euler.png)"
    );
    let md = dir.file("report.md")?;
    io::write_atomic(&md, t.as_bytes())?;
    let js = json!({
        "experiment": "simulate",
        "files": dir.listing(),
        "source": source,
        "groups": o.groups,
        "images_per_group": o.images_per_group,
        "repetitions": o.repetitions,
        "noise_px": o.noise_px,
        "seed": o.seed,
        "seconds": sim.seconds,
        "euler_convention": "ZYX: R = Rz(yaw) Ry(pitch) Rx(roll), degrees",
        "table5": sim.groups.iter().map(|g| json!({
            "images": g.images,
            "calibrated": g.euler_deg.len(),
            "mean_deg": (!g.euler_deg.is_empty()).then_some(g.mean_deg),
            "std_deg": (g.euler_deg.len() > 1).then_some(g.std_deg),
            "euler_deg": g.euler_deg,
            "failures": g.failures,
        })).collect::<Vec<_>>(),
        "average_std_deg": sim.average_std_deg,
        "paper_average_std_deg": PAPER_TABLE5_AVE_STD,
        "truth_euler_deg": sim.truth.map(|t| t.1),
        "worst_error_deg": sim.worst_error_deg,
    });
    let jp = dir.file(REPORT_JSON)?;
    io::write_atomic(&jp, &io::json_text(&js))?;
    dir.sweep()?;
    Ok(vec![md, jp, fig])
}

/// Where [`rendered_views`] takes its scenes' seeds from: view `i` shows street `RENDER_SEED_BASE + i`.
const RENDER_SEED_BASE: u64 = 100;

/// The lines detected in 12 rendered street views of `camera` mounted with System 1's `R_ic` (eq. 26)
/// at the readings of Table 3a, and that `R_ic`: the default observations of the perturbation
/// experiment.
pub fn rendered_views(
    camera: &Camera,
    backend: &Backend,
) -> Result<(Vec<ImageObservation>, Matrix3<f64>)> {
    let truth = crate::synth::system1_r_ic();
    let mut det = Detector::on(*camera, DetectOptions::default(), backend)?;
    let mut views = Vec::new();
    for (i, reading) in crate::synth::system1_readings().into_iter().enumerate() {
        let scene = FacadeScene::street(RENDER_SEED_BASE + i as u64);
        let img = scene.render(camera, &truth, &reading, PixelFormat::Gray8, i as u64)?;
        views.push(ImageObservation {
            name: format!("rendered{:02}", i + 1),
            reading,
            lines: det.detect(&img, None)?.plumb_lines(),
        });
    }
    Ok((views, truth))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation::{rot_x, rot_y, rot_z};

    #[test]
    fn angles_are_averaged_on_the_circle() {
        // Yaws either side of 180 average to 180, with the spread they have (not 205°).
        let (mean, std) = mean_std(&[[177.0, 1.0, 88.0], [-179.0, 1.0, 88.0], [176.0, 1.0, 88.0]]);
        assert!((wrapped(mean[0], 178.0)).abs() < 0.01, "mean {}", mean[0]);
        assert!((std[0] - 2.6458).abs() < 1e-3, "std {}", std[0]);
        assert!((mean[1] - 1.0).abs() < 1e-12 && std[1].abs() < 1e-12);
        let (mean, std) = mean_std(&[]);
        assert!(mean[0].is_nan() && std[0].is_nan());
        let (mean, std) = mean_std(&[[3.0, 1.0, 88.0]]);
        assert!(
            (mean[0] - 3.0).abs() < 1e-9 && std[0].is_nan(),
            "one value has no spread"
        );
    }

    #[test]
    fn half_turn_twins_are_set_aside() {
        let truth = rot_x(1.5);
        let twin = rot_z(std::f64::consts::PI) * truth;
        let near = rot_y(0.01) * truth;
        let found = vec![(0, near), (1, twin), (2, truth)];
        // Against the truth.
        let (kept, twins) = split_twins(found.clone(), Some(truth));
        assert_eq!(kept.iter().map(|k| k.0).collect::<Vec<_>>(), [0, 2]);
        assert_eq!(twins.len(), 1);
        assert!(twins[0]
            .1
            .starts_with("repetition 2: a mounting 180.0° from the true mounting"));
        // Without it, against the group's majority.
        let (kept, twins) = split_twins(found, None);
        assert_eq!(kept.len(), 2);
        assert!(
            twins[0].1.contains("the group's other calibrations"),
            "{}",
            twins[0].1
        );
    }
}
