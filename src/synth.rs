//! Synthetic rigs and plumb-line observations with known truth, for tests, benchmarks and the demo.
//!
//! A view is made by placing vertical 3-D segments (plumb lines) in front of a camera mounted with a known
//! `R_ic` and tilted by a given reading, projecting them through the division model, clipping them to the
//! image and adding Gaussian endpoint noise. "Wrong" lines are segments tilted away from the vertical.
//! Everything is seeded: the same seed gives the same data on every machine.
//!
//! The paper's System 1 (Table 1, eq. 22, Table 3a, eq. 26) is built in.

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{Error, Result};
use crate::geometry::rotation::{orthonormalize, rot_z};
use crate::geometry::{parse_angle_deg, Camera, Distortion, Reading};
use crate::solve::ImageObservation;

/// Table 3a: System 1 readings (theta, phi) exactly as printed, degrees-minutes-seconds.
pub const TABLE_3A: [(&str, &str); 12] = [
    ("1°41'21\"", "−0°26'12\""),
    ("7°15'8\"", "2°48'38\""),
    ("−5°36'24\"", "−6°37'34\""),
    ("1°14'16\"", "4°16'53\""),
    ("−0°21'50\"", "−6°16'36\""),
    ("5°7'34\"", "−3°24'27\""),
    ("0°44'33\"", "−0°14'51\""),
    ("−2°53'53\"", "−6°11'21\""),
    ("−6°20'5\"", "−0°41'4\""),
    ("−6°36'41\"", "−6°26'12\""),
    ("3°42'48\"", "−7°30'0\""),
    ("3°51'33\"", "4°59'42\""),
];

/// Table 3b: System 2 readings (theta, phi) as printed, decimal degrees.
pub const TABLE_3B: [(&str, &str); 18] = [
    ("0.01", "−0.03"),
    ("−3.15", "−1.94"),
    ("−1.53", "−1.43"),
    ("1.78", "−0.20"),
    ("2.94", "−0.26"),
    ("4.09", "−0.59"),
    ("5.75", "−0.28"),
    ("7.56", "−0.57"),
    ("−9.36", "−1.85"),
    ("−1.53", "−5.75"),
    ("−4.54", "−6.57"),
    ("6.12", "−6.88"),
    ("2.18", "−5.05"),
    ("−0.42", "5.77"),
    ("3.05", "3.25"),
    ("−2.00", "4.07"),
    ("−0.04", "2.95"),
    ("0.75", "0.89"),
];

/// The division parameter used for the synthetic System 1 lens (the paper's k1 of eq. 24, read as our
/// focal-normalised lambda: about 1.6% barrel distortion at the corners).
pub const SYSTEM1_LAMBDA: f64 = -0.0994;

/// System 1's camera: 4090 x 3072, `K_1` of eq. (22), with or without [`SYSTEM1_LAMBDA`].
pub fn system1_camera(distorted: bool) -> Camera {
    Camera {
        width: 4090,
        height: 3072,
        fx: 6428.2619,
        fy: 6425.1360,
        cx: 2061.0438,
        cy: 1546.1847,
        distortion: if distorted {
            Distortion::Division {
                lambda: SYSTEM1_LAMBDA,
            }
        } else {
            Distortion::None
        },
    }
}

/// The camera of the rendered street views (the demo's assets and the detection tests): 1024 x 768,
/// focal length 1100 px, division `lambda = -0.12` (about 3% barrel distortion at the corners).
pub fn street_camera() -> Camera {
    Camera {
        width: 1024,
        height: 768,
        fx: 1100.0,
        fy: 1100.0,
        cx: 515.3,
        cy: 381.7,
        distortion: Distortion::Division { lambda: -0.12 },
    }
}

/// The camera of the strongly tilted street views (issue 12): 2048 x 1536, `fx = fy = 1500` px, or
/// `fx = fy = 0.75 * width` (1536 px) when `wide`, division `lambda = -0.12`.
pub fn slant_camera(wide: bool) -> Camera {
    let f = if wide { 0.75 * 2048.0 } else { 1500.0 };
    Camera {
        width: 2048,
        height: 1536,
        fx: f,
        fy: f,
        cx: 1027.4,
        cy: 765.8,
        distortion: Distortion::Division { lambda: -0.12 },
    }
}

/// A seeded reading that tilts a camera on [`system1_nominal_mount`] so strongly that the plumb lines
/// of `render::FacadeScene::slanted_street` (feature `app`) slant by 5-15 degrees in the image and converge
/// strongly: `|theta|` of 6-10 degrees and `|phi|` of 4-7 degrees, signs drawn.
pub fn slanted_reading(seed: u64) -> Result<Reading> {
    let mut rng = Rng::new(seed ^ 0x7117_5EED);
    let mut sign = || if rng.next_u64() % 2 == 0 { 1.0 } else { -1.0 };
    let (s1, s2) = (sign(), sign());
    let theta = s1 * rng.range(6.0, 10.0);
    let phi = s2 * rng.range(4.0, 7.0);
    Reading::new(theta, phi)
}

/// System 1's `R_ic` as the paper reports it (eq. 26), projected onto SO(3) (its 4-digit print is not
/// exactly orthonormal).
pub fn system1_r_ic() -> Matrix3<f64> {
    orthonormalize(&Matrix3::new(
        0.9996, -0.0014, 0.0297, -0.0296, 0.0127, 0.9995, -0.0017, -0.9999, 0.0127,
    ))
}

/// The paper's starting guess for System 1 (eq. 19).
pub fn system1_nominal_mount() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
}

/// Parses a table of printed readings.
pub fn parse_table(table: &[(&str, &str)]) -> Result<Vec<Reading>> {
    table
        .iter()
        .map(|(t, p)| Reading::new(parse_angle_deg(t)?, parse_angle_deg(p)?))
        .collect()
}

/// System 1's twelve readings (Table 3a).
pub fn system1_readings() -> Vec<Reading> {
    // The table is a constant known to parse; the unit tests check it.
    parse_table(&TABLE_3A).unwrap_or_default()
}

/// A small, fast, seedable generator (SplitMix64) with uniform and Gaussian draws.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Rng {
            state: seed ^ 0x9E37_79B9_7F4A_7C15,
            spare: None,
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// Uniformly distributed unit vector.
    pub fn unit_vector(&mut self) -> Vector3<f64> {
        loop {
            let v = Vector3::new(self.normal(), self.normal(), self.normal());
            let n = v.norm();
            if n > 1e-9 {
                return v / n;
            }
        }
    }
}

/// How synthetic views are made.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOptions {
    /// Lines per view (plumb and wrong together).
    pub lines_per_view: usize,
    /// Shortest visible line, pixels (the paper's D).
    pub min_length_px: f64,
    /// Standard deviation of the Gaussian noise on each endpoint coordinate, pixels.
    pub noise_px: f64,
    /// Fraction of lines that are not plumb.
    pub outlier_fraction: f64,
    /// Range of tilt from the vertical of the wrong lines, degrees.
    pub outlier_tilt_deg: (f64, f64),
    /// Distance range of the lines from the camera, metres.
    pub depth_m: (f64, f64),
    /// Length range of the 3-D segments, metres.
    pub length_m: (f64, f64),
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            lines_per_view: 10,
            min_length_px: 200.0,
            noise_px: 1.0,
            outlier_fraction: 0.0,
            outlier_tilt_deg: (2.0, 30.0),
            depth_m: (8.0, 60.0),
            length_m: (3.0, 25.0),
        }
    }
}

/// A synthetic line and whether it is truly plumb.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticLine {
    /// Noisy raw endpoints `[x1, y1, x2, y2]`.
    pub endpoints: [f64; 4],
    /// Whether the 3-D segment is vertical.
    pub plumb: bool,
}

/// Attempts per line before giving up on the scene.
const MAX_TRIES_PER_LINE: usize = 500;
/// Samples along a 3-D segment when clipping it to the image.
const CLIP_SAMPLES: usize = 64;

/// Generates one view of `count` lines, `outliers` of them not plumb.
pub fn synthetic_view(
    camera: &Camera,
    r_ic: &Matrix3<f64>,
    reading: &Reading,
    count: usize,
    outliers: usize,
    options: &SceneOptions,
    rng: &mut Rng,
) -> Result<Vec<SyntheticLine>> {
    // Camera -> geodetic (heading 0): X_g = R_i R_ic X_c.
    let r_gc = reading.rotation()? * r_ic;
    let r_cg = r_gc.transpose();
    let mut out = Vec::with_capacity(count);
    let mut tries = 0;
    while out.len() < count {
        tries += 1;
        if tries > MAX_TRIES_PER_LINE * count.max(1) {
            return Err(Error::invalid(
                "synthetic scene",
                format!(
                    "could not place {count} lines of at least {} px in the image",
                    options.min_length_px
                ),
            ));
        }
        let plumb = out.len() >= outliers;
        let dir_g = if plumb {
            Vector3::z()
        } else {
            let tilt = rng
                .range(options.outlier_tilt_deg.0, options.outlier_tilt_deg.1)
                .to_radians();
            let azimuth = rng.range(0.0, 2.0 * std::f64::consts::PI);
            rot_z(azimuth) * Vector3::new(tilt.sin(), 0.0, tilt.cos())
        };
        let dir_c = r_cg * dir_g;
        let pixel = Vector2::new(
            rng.range(0.0, camera.width as f64 - 1.0),
            rng.range(0.0, camera.height as f64 - 1.0),
        );
        let base = camera.ray(&pixel) * rng.range(options.depth_m.0, options.depth_m.1);
        let length = rng.range(options.length_m.0, options.length_m.1);
        let t0 = -rng.uniform() * length;
        let Some([a, b]) = clip_segment(camera, &base, &dir_c, t0, t0 + length) else {
            continue;
        };
        if (a - b).norm() < options.min_length_px {
            continue;
        }
        let mut e = [a.x, a.y, b.x, b.y];
        for v in &mut e {
            *v += options.noise_px * rng.normal();
        }
        // Noise must not push an endpoint out of the image.
        let inside = |x: f64, y: f64| camera.contains(&Vector2::new(x, y), 0.0);
        if !(inside(e[0], e[1]) && inside(e[2], e[3])) {
            continue;
        }
        out.push(SyntheticLine {
            endpoints: e,
            plumb,
        });
    }
    // Interleave plumb and wrong lines so no consumer can rely on the order.
    for i in (1..out.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        out.swap(i, j);
    }
    Ok(out)
}

/// The visible part of the segment `base + t dir`, `t` in `[t0, t1]`: raw endpoints, or `None`.
fn clip_segment(
    camera: &Camera,
    base: &Vector3<f64>,
    dir: &Vector3<f64>,
    t0: f64,
    t1: f64,
) -> Option<[Vector2<f64>; 2]> {
    let visible = |t: f64| -> Option<Vector2<f64>> {
        let p = camera.project(&(base + dir * t))?;
        (p.x >= 0.0
            && p.y >= 0.0
            && p.x <= camera.width as f64 - 1.0
            && p.y <= camera.height as f64 - 1.0)
            .then_some(p)
    };
    let ts: Vec<f64> = (0..=CLIP_SAMPLES)
        .map(|k| t0 + (t1 - t0) * k as f64 / CLIP_SAMPLES as f64)
        .collect();
    // Longest run of visible samples.
    let (mut best, mut run_start) = (None::<(usize, usize)>, None::<usize>);
    for (k, &t) in ts.iter().enumerate() {
        if visible(t).is_some() {
            let s = *run_start.get_or_insert(k);
            if best.is_none_or(|(bs, be)| k - s > be - bs) {
                best = Some((s, k));
            }
        } else {
            run_start = None;
        }
    }
    let (s, e) = best?;
    let refine = |inside: f64, outside: f64| -> f64 {
        let (mut a, mut b) = (inside, outside);
        for _ in 0..40 {
            let m = 0.5 * (a + b);
            if visible(m).is_some() {
                a = m;
            } else {
                b = m;
            }
        }
        a
    };
    let ta = if s > 0 {
        refine(ts[s], ts[s - 1])
    } else {
        ts[s]
    };
    let tb = if e < CLIP_SAMPLES {
        refine(ts[e], ts[e + 1])
    } else {
        ts[e]
    };
    Some([visible(ta)?, visible(tb)?])
}

/// Views for every reading, named `view01`, `view02`, ...; returns them and each line's plumb flag.
pub fn synthetic_observations(
    camera: &Camera,
    r_ic: &Matrix3<f64>,
    readings: &[Reading],
    options: &SceneOptions,
    seed: u64,
) -> Result<(Vec<ImageObservation>, Vec<Vec<bool>>)> {
    let mut rng = Rng::new(seed);
    let mut views = Vec::with_capacity(readings.len());
    let mut truth = Vec::with_capacity(readings.len());
    for (i, reading) in readings.iter().enumerate() {
        let expected = options.outlier_fraction * options.lines_per_view as f64;
        let mut outliers = expected.floor() as usize;
        if rng.uniform() < expected - expected.floor() {
            outliers += 1;
        }
        let lines = synthetic_view(
            camera,
            r_ic,
            reading,
            options.lines_per_view,
            outliers.min(options.lines_per_view),
            options,
            &mut rng,
        )?;
        truth.push(lines.iter().map(|l| l.plumb).collect());
        views.push(ImageObservation {
            name: format!("view{:02}", i + 1),
            reading: *reading,
            lines: lines.iter().map(|l| l.endpoints).collect(),
        });
    }
    Ok((views, truth))
}

/// Random readings uniformly within `±max_deg` on both axes (always inside the sensor's domain).
pub fn random_readings(count: usize, max_deg: f64, rng: &mut Rng) -> Vec<Reading> {
    (0..count)
        .map(|_| Reading {
            theta_deg: rng.range(-max_deg, max_deg),
            phi_deg: rng.range(-max_deg, max_deg),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_parse() {
        let a = parse_table(&TABLE_3A).expect("table 3a");
        assert_eq!(a.len(), 12);
        assert!((a[2].theta_deg + (5.0 + 36.0 / 60.0 + 24.0 / 3600.0)).abs() < 1e-12);
        let b = parse_table(&TABLE_3B).expect("table 3b");
        assert_eq!(b[8].theta_deg, -9.36);
    }

    #[test]
    fn synthetic_plumb_lines_are_plumb() {
        let cam = system1_camera(true);
        let r_ic = system1_r_ic();
        let opts = SceneOptions {
            noise_px: 0.0,
            ..SceneOptions::default()
        };
        let (views, _) =
            synthetic_observations(&cam, &r_ic, &system1_readings(), &opts, 7).expect("views");
        for v in &views {
            let h = r_ic.transpose() * v.reading.up_in_inclinometer().expect("up");
            for l in &v.lines {
                let line = crate::solve::PlumbLine::new(&cam, 0, 0, *l);
                assert!(line.weighted_residual(&h).abs() < 1e-6);
                let len = ((l[0] - l[2]).powi(2) + (l[1] - l[3]).powi(2)).sqrt();
                assert!(len >= 200.0);
            }
        }
    }
}
