//! Ray-traced test scenes with known truth, seen by a tilted, distorted camera with a known `R_ic`:
//! [`FacadeScene`], a street of buildings with windows (detection, calibration from images, the demo),
//! and [`StripeWall`], a wall of vertical (plumb) stripes (the warp tests). The stripe wall, seen by a tilted,
//! distorted camera with a known `R_ic`, anti-aliased by supersampling, with optional noise.
//!
//! Every raw pixel is undistorted, turned into a ray, rotated into the geodetic frame
//! (`X_g = R_i R_ic X_c`, heading 0) and intersected with the wall `Y_g = distance`; the stripe
//! pattern depends on `X_g` only, so every stripe edge is a plumb line.

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::Result;
use crate::filter::gaussian_blur;
use crate::geometry::{Camera, Reading};
use crate::image::{Image, PixelFormat};
use crate::synth::Rng;

/// A wall of vertical stripes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripeWall {
    /// Distance of the wall along geodetic north (Y_g), metres.
    pub distance: f64,
    /// Stripe period along X_g, metres; the bright half starts at `X_g = k * period`.
    pub period: f64,
    /// Dark and bright levels in [0, 1].
    pub levels: (f64, f64),
    /// Supersamples per pixel side.
    pub supersample: u32,
    /// Gaussian noise standard deviation, in levels of the output type.
    pub noise: f64,
}

impl Default for StripeWall {
    fn default() -> Self {
        StripeWall {
            distance: 10.0,
            period: 0.5,
            levels: (0.15, 0.85),
            supersample: 4,
            noise: 0.0,
        }
    }
}

impl StripeWall {
    /// X_g of the stripe edges (bright starts) visible near the optical axis, `count` of them
    /// either side of zero.
    pub fn edge_positions(&self, count: i32) -> Vec<f64> {
        (-count..=count).map(|k| k as f64 * self.period).collect()
    }

    /// Raw pixel of the wall point (X_g, distance, Z_g), if the camera sees it.
    pub fn project(
        &self,
        camera: &Camera,
        r_ic: &Matrix3<f64>,
        reading: &Reading,
        x_g: f64,
        z_g: f64,
    ) -> Result<Option<Vector2<f64>>> {
        let r_gc = reading.rotation()? * r_ic;
        let p_c = r_gc.transpose() * Vector3::new(x_g, self.distance, z_g);
        Ok(camera.project(&p_c))
    }

    /// Renders the wall as seen by `camera` mounted with `r_ic` at `reading`.
    pub fn render(
        &self,
        camera: &Camera,
        r_ic: &Matrix3<f64>,
        reading: &Reading,
        format: PixelFormat,
        seed: u64,
    ) -> Result<Image> {
        let r_gc = reading.rotation()? * r_ic;
        let plane = supersample(camera, self.supersample, |p| {
            let d = r_gc * camera.ray(p);
            if d.y > 0.0 {
                let xg = d.x * self.distance / d.y;
                let phase = (xg / self.period).rem_euclid(1.0);
                if phase < 0.5 {
                    self.levels.1
                } else {
                    self.levels.0
                }
            } else {
                0.0
            }
        });
        Ok(quantize(
            &plane,
            camera.width,
            camera.height,
            format,
            self.noise,
            seed,
        ))
    }
}

/// Every pixel's level averaged over `n x n` sample points (`shade` of a raw pixel position), in
/// parallel over rows.
fn supersample(camera: &Camera, n: u32, shade: impl Fn(&Vector2<f64>) -> f64 + Sync) -> Vec<f64> {
    let n = n.max(1);
    let w = camera.width as usize;
    let mut plane = vec![0.0f64; w * camera.height as usize];
    plane.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, v) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    let p = Vector2::new(
                        x as f64 - 0.5 + (sx as f64 + 0.5) / n as f64,
                        y as f64 - 0.5 + (sy as f64 + 0.5) / n as f64,
                    );
                    acc += shade(&p);
                }
            }
            *v = acc / (n * n) as f64;
        }
    });
    plane
}

/// Levels in [0, 1] -> a frame of `format` (every channel alike) with Gaussian noise of `noise`
/// levels, one generator per row seeded from `seed`: the same image on any thread count.
fn quantize(
    plane: &[f64],
    width: u32,
    height: u32,
    format: PixelFormat,
    noise: f64,
    seed: u64,
) -> Image {
    let mut img = Image::new(width, height, format);
    let max = format.max_value() as f64;
    let (c, b) = (
        format.channels() as usize,
        format.bytes_per_channel() as usize,
    );
    let row_bytes = img.row_bytes();
    img.data
        .par_chunks_mut(row_bytes)
        .zip(plane.par_chunks(width as usize))
        .enumerate()
        .for_each(|(y, (row, src))| {
            let mut rng = Rng::new(seed ^ (y as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            for (x, s) in src.iter().enumerate() {
                let v = (s * max + noise * rng.normal()).round().clamp(0.0, max);
                for ch in 0..c {
                    let off = (x * c + ch) * b;
                    if b == 1 {
                        row[off] = v as u8;
                    } else {
                        row[off..off + 2].copy_from_slice(&(v as u16).to_le_bytes());
                    }
                }
            }
        });
    img
}

/// One building face: a vertical rectangle with a regular grid of windows.
///
/// Its bottom-left corner is `origin` (geodetic, metres, camera at the origin); it runs `size.0` metres
/// along the horizontal direction at `heading` (radians from +X_g towards +Y_g) and `size.1` metres up,
/// with `windows.0 x windows.1` windows of `window_size`, `pitch` apart, the first `inset` from the corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Facade {
    /// Bottom-left corner, geodetic metres.
    pub origin: Vector3<f64>,
    /// Direction of the facade's width in the horizontal plane, radians from +X_g towards +Y_g.
    pub heading: f64,
    /// Width and height, metres.
    pub size: (f64, f64),
    /// Window grid: columns and rows.
    pub windows: (u32, u32),
    /// Window width and height, metres.
    pub window_size: (f64, f64),
    /// Window pitch along the width and the height, metres.
    pub pitch: (f64, f64),
    /// Offset of the first window from the bottom-left corner, metres.
    pub inset: (f64, f64),
    /// Wall and window levels in [0, 1].
    pub levels: (f64, f64),
}

impl Facade {
    /// A facade of `size` filled with as many windows of `(window_size, pitch, inset)` as fit.
    pub fn gridded(
        origin: Vector3<f64>,
        heading: f64,
        size: (f64, f64),
        (window_size, pitch, inset): ((f64, f64), (f64, f64), (f64, f64)),
        levels: (f64, f64),
    ) -> Self {
        let fit = |extent: f64, inset: f64, window: f64, pitch: f64| {
            ((extent - inset - window) / pitch).floor().max(0.0) as u32 + 1
        };
        Facade {
            origin,
            heading,
            size,
            windows: (
                fit(size.0, inset.0, window_size.0, pitch.0),
                fit(size.1, inset.1, window_size.1, pitch.1),
            ),
            window_size,
            pitch,
            inset,
            levels,
        }
    }

    /// Unit vector along the facade's width.
    pub fn along(&self) -> Vector3<f64> {
        Vector3::new(self.heading.cos(), self.heading.sin(), 0.0)
    }

    /// Ray (from the origin, direction `d`) hit: distance parameter and facade coordinates (u, z).
    fn hit(&self, d: &Vector3<f64>) -> Option<(f64, f64, f64)> {
        let a = self.along();
        let n = Vector3::new(-a.y, a.x, 0.0);
        let den = n.dot(d);
        if den.abs() < 1e-12 {
            return None;
        }
        let t = n.dot(&self.origin) / den;
        if t <= 0.0 {
            return None;
        }
        let p = d * t - self.origin;
        let u = p.dot(&a);
        let z = p.z;
        (u >= 0.0 && u <= self.size.0 && z >= 0.0 && z <= self.size.1).then_some((t, u, z))
    }

    /// Level at facade coordinates (u, z).
    fn level(&self, u: f64, z: f64) -> f64 {
        let (cols, rows) = self.windows;
        let iu = ((u - self.inset.0) / self.pitch.0).floor();
        let iz = ((z - self.inset.1) / self.pitch.1).floor();
        let in_grid = iu >= 0.0 && iz >= 0.0 && iu < cols as f64 && iz < rows as f64;
        let du = u - self.inset.0 - iu * self.pitch.0;
        let dz = z - self.inset.1 - iz * self.pitch.1;
        if in_grid && du < self.window_size.0 && dz < self.window_size.1 {
            self.levels.1
        } else {
            self.levels.0
        }
    }

    /// The facade's vertical edges as (u, z_bottom, z_top): its two sides and both sides of every
    /// window.
    pub fn vertical_edges(&self) -> Vec<(f64, f64, f64)> {
        let mut edges = vec![(0.0, 0.0, self.size.1), (self.size.0, 0.0, self.size.1)];
        for i in 0..self.windows.0 {
            for j in 0..self.windows.1 {
                let u = self.inset.0 + i as f64 * self.pitch.0;
                let z = self.inset.1 + j as f64 * self.pitch.1;
                edges.push((u, z, z + self.window_size.1));
                edges.push((u + self.window_size.0, z, z + self.window_size.1));
            }
        }
        edges
    }
}

/// A leaning pole (a crane jib, a tilted mast): a dark strip in a plane of constant `Y_g`, whose long
/// edges are straight, near vertical and not plumb: the clutter the vanishing-point consensus must
/// reject.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaningPole {
    /// Bottom centre, geodetic metres.
    pub base: Vector3<f64>,
    /// Lean from the vertical in the X_g-Z_g plane, radians.
    pub lean: f64,
    /// Length and width, metres.
    pub size: (f64, f64),
    /// Level in [0, 1].
    pub level: f64,
}

impl LeaningPole {
    fn hit(&self, d: &Vector3<f64>) -> Option<f64> {
        if d.y <= 1e-12 {
            return None;
        }
        let t = self.base.y / d.y;
        let p = d * t - self.base;
        let along = p.x * self.lean.sin() + p.z * self.lean.cos();
        let across = p.x * self.lean.cos() - p.z * self.lean.sin();
        (along >= 0.0 && along <= self.size.0 && across.abs() <= 0.5 * self.size.1).then_some(t)
    }
}

/// A street of facades under a bright sky above a dark ground, for detection tests, benchmarks and
/// the demo: every vertical facade and window edge is a plumb line; window sills and lintels are
/// horizontal clutter, and leaning poles are near-vertical clutter.
#[derive(Debug, Clone, PartialEq)]
pub struct FacadeScene {
    /// The buildings.
    pub facades: Vec<Facade>,
    /// Leaning poles in front of them.
    pub poles: Vec<LeaningPole>,
    /// Sky and ground levels in [0, 1] (the sky's is used where [`FacadeScene::sky`] is `None`).
    pub background: (f64, f64),
    /// A sky whose level changes with elevation (`None`: the uniform `background.0`).
    pub sky: Option<SkyGradient>,
    /// Ground plane height `Z_g`, metres (the camera is at 0).
    pub ground_z: f64,
    /// Supersamples per pixel side (anti-aliasing).
    pub supersample: u32,
    /// Gaussian blur standard deviation applied after rendering, pixels (0: none).
    pub blur_px: f64,
    /// Gaussian noise standard deviation, in levels of the output type.
    pub noise: f64,
}

/// A sky whose level rises linearly with elevation above the horizon, from `horizon` to `zenith`
/// at `top_deg` and constant above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkyGradient {
    /// Level at the horizon, in [0, 1].
    pub horizon: f64,
    /// Level from `top_deg` up, in [0, 1].
    pub zenith: f64,
    /// Elevation where the gradient ends, degrees.
    pub top_deg: f64,
}

impl Default for SkyGradient {
    /// From 0.2 at the horizon (darker than the facades) to 0.95 at 30° (brighter).
    fn default() -> Self {
        SkyGradient {
            horizon: 0.2,
            zenith: 0.95,
            top_deg: 30.0,
        }
    }
}

impl SkyGradient {
    /// Level along geodetic direction `d`.
    pub fn level(&self, d: &Vector3<f64>) -> f64 {
        let elevation = d.z.atan2(d.x.hypot(d.y)).to_degrees();
        let t = (elevation / self.top_deg.max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        self.horizon + (self.zenith - self.horizon) * t
    }

    /// Elevation where the sky has `level`, degrees (`None` if it never has).
    pub fn elevation_of(&self, level: f64) -> Option<f64> {
        let t = (level - self.horizon) / (self.zenith - self.horizon);
        (0.0..=1.0).contains(&t).then_some(t * self.top_deg)
    }
}

/// Visibility samples along a 3-D edge when listing the true plumb lines.
const EDGE_SAMPLES: usize = 600;
/// Offset into the facade used to test an edge's visibility, metres.
const EDGE_INSET_M: f64 = 0.02;

impl FacadeScene {
    /// A seeded street: three to four facades at 14-45 m with window grids, spread across the view
    /// of a camera looking along +Y_g from 8-14 m above the ground (a raised survey position, so the
    /// buildings fill the frame).
    pub fn street(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let ground_z = -rng.range(8.0, 14.0);
        let mut facades = Vec::new();
        let count = 3 + (rng.next_u64() % 2) as usize;
        let mut x = -rng.range(14.0, 20.0);
        let wall_levels = [0.42, 0.62, 0.52, 0.72];
        for i in 0..count {
            let distance = rng.range(14.0, 45.0);
            let heading = rng.range(-0.45, 0.45);
            let width = rng.range(9.0, 20.0);
            let height = rng.range(25.0, 55.0);
            let pitch = (rng.range(2.4, 3.6), rng.range(3.0, 3.6));
            let window_size = (
                pitch.0 * rng.range(0.35, 0.6),
                pitch.1 * rng.range(0.45, 0.65),
            );
            let inset = (rng.range(0.6, 1.4), rng.range(1.0, 2.0));
            facades.push(Facade::gridded(
                Vector3::new(x, distance, ground_z),
                heading,
                (width, height),
                (window_size, pitch, inset),
                (wall_levels[i % wall_levels.len()], rng.range(0.1, 0.22)),
            ));
            x += width * heading.cos() + rng.range(1.0, 6.0);
        }
        let poles = (0..2)
            .map(|_| {
                let lean = rng.range(3.0, 10.0).to_radians()
                    * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                LeaningPole {
                    base: Vector3::new(rng.range(-6.0, 6.0), rng.range(9.0, 13.0), ground_z),
                    lean,
                    size: (rng.range(14.0, 30.0), rng.range(0.3, 0.6)),
                    level: 0.05,
                }
            })
            .collect();
        FacadeScene {
            facades,
            poles,
            background: (0.92, 0.3),
            sky: None,
            ground_z,
            supersample: 4,
            blur_px: 0.7,
            noise: 2.0,
        }
    }

    /// A seeded street for strongly tilted, wide views (issue 12): four to five tall facades at
    /// 18-50 m in front of a camera 6-10 m above the ground, each with window columns (narrow windows
    /// stacked with short gaps, so each column's edges are collinear segments separated by gaps), under
    /// a [`SkyGradient`] running from darker than every facade at the horizon to brighter than every
    /// facade at 30° elevation, so the contrast of a facade side against the sky fades and changes sign
    /// along it. One leaning pole.
    pub fn slanted_street(seed: u64) -> Self {
        let mut rng = Rng::new(seed ^ 0x51A7_5EED);
        let ground_z = -rng.range(6.0, 10.0);
        let mut facades = Vec::new();
        let count = 4 + (rng.next_u64() % 2) as usize;
        let mut x = -rng.range(24.0, 32.0);
        let wall_levels = [0.45, 0.62, 0.53, 0.7, 0.58];
        for i in 0..count {
            let distance = rng.range(18.0, 50.0);
            let heading = rng.range(-0.35, 0.35);
            let width = rng.range(8.0, 16.0);
            let height = rng.range(30.0, 60.0);
            let pitch = (rng.range(2.2, 3.2), rng.range(2.8, 3.4));
            let window_size = (
                pitch.0 * rng.range(0.3, 0.5),
                pitch.1 - rng.range(0.45, 0.8),
            );
            let inset = (rng.range(0.6, 1.4), rng.range(1.0, 2.0));
            facades.push(Facade::gridded(
                Vector3::new(x, distance, ground_z),
                heading,
                (width, height),
                (window_size, pitch, inset),
                (wall_levels[i % wall_levels.len()], rng.range(0.1, 0.2)),
            ));
            x += width * heading.cos() + rng.range(3.0, 9.0);
        }
        let lean = rng.range(4.0, 9.0).to_radians() * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let poles = vec![LeaningPole {
            base: Vector3::new(rng.range(-6.0, 6.0), rng.range(10.0, 14.0), ground_z),
            lean,
            size: (rng.range(14.0, 24.0), rng.range(0.3, 0.5)),
            level: 0.05,
        }];
        FacadeScene {
            facades,
            poles,
            background: (0.92, 0.3),
            sky: Some(SkyGradient::default()),
            ground_z,
            supersample: 4,
            blur_px: 0.7,
            noise: 2.0,
        }
    }

    /// Sky level along geodetic direction `d` (above the horizon).
    pub fn sky_level(&self, d: &Vector3<f64>) -> f64 {
        match &self.sky {
            Some(g) => g.level(d),
            None => self.background.0,
        }
    }

    /// Nearest facade hit along geodetic direction `d`: (facade index, t, u, z).
    fn nearest(&self, d: &Vector3<f64>) -> Option<(usize, f64, f64, f64)> {
        let mut best: Option<(usize, f64, f64, f64)> = None;
        for (i, f) in self.facades.iter().enumerate() {
            if let Some((t, u, z)) = f.hit(d) {
                if best.is_none_or(|b| t < b.1) {
                    best = Some((i, t, u, z));
                }
            }
        }
        best
    }

    /// Scene level along geodetic direction `d`.
    fn shade(&self, d: &Vector3<f64>) -> f64 {
        let pole = self
            .poles
            .iter()
            .filter_map(|p| p.hit(d).map(|t| (t, p.level)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let facade = self.nearest(d);
        if let Some((tp, level)) = pole {
            if facade.is_none_or(|f| tp < f.1) {
                return level;
            }
        }
        match facade {
            Some((i, _, u, z)) => self.facades[i].level(u, z),
            None if d.z < 0.0 => self.background.1,
            None => self.sky_level(d),
        }
    }

    /// Renders the scene as seen by `camera` mounted with `r_ic` at `reading` (heading 0).
    pub fn render(
        &self,
        camera: &Camera,
        r_ic: &Matrix3<f64>,
        reading: &Reading,
        format: PixelFormat,
        seed: u64,
    ) -> Result<Image> {
        let r_gc = reading.rotation()? * r_ic;
        let mut plane = supersample(camera, self.supersample, |p| {
            self.shade(&(r_gc * camera.ray(p)))
        });
        if self.blur_px > 0.0 {
            gaussian_blur(
                &mut plane,
                camera.width as usize,
                camera.height as usize,
                self.blur_px,
            );
        }
        Ok(quantize(
            &plane,
            camera.width,
            camera.height,
            format,
            self.noise,
            seed,
        ))
    }

    /// The visible true plumb lines at least `min_length_px` long, as raw-pixel endpoints
    /// `[x1, y1, x2, y2]` (an edge hidden in part gives one line per visible run).
    pub fn plumb_lines(
        &self,
        camera: &Camera,
        r_ic: &Matrix3<f64>,
        reading: &Reading,
        min_length_px: f64,
    ) -> Result<Vec<[f64; 4]>> {
        let r_cg = (reading.rotation()? * r_ic).transpose();
        let mut out = Vec::new();
        for (fi, f) in self.facades.iter().enumerate() {
            let a = f.along();
            for (u, z0, z1) in f.vertical_edges() {
                // Test visibility just inside the facade, on the side the edge belongs to.
                let inner = if u <= 0.0 {
                    EDGE_INSET_M
                } else if u >= f.size.0 {
                    -EDGE_INSET_M
                } else {
                    0.0
                };
                let mut run: Option<(Vector2<f64>, Vector2<f64>)> = None;
                let mut flush = |run: &mut Option<(Vector2<f64>, Vector2<f64>)>| {
                    if let Some((p, q)) = run.take() {
                        if (p - q).norm() >= min_length_px {
                            out.push([p.x, p.y, q.x, q.y]);
                        }
                    }
                };
                for k in 0..=EDGE_SAMPLES {
                    let z = z0 + (z1 - z0) * k as f64 / EDGE_SAMPLES as f64;
                    let pg = f.origin + a * u + Vector3::new(0.0, 0.0, z);
                    let probe = pg + a * inner;
                    let unoccluded = |q: &Vector3<f64>| {
                        self.nearest(q)
                            .is_some_and(|(i, t, _, _)| i == fi && (t - 1.0).abs() < 1e-6)
                            && !self.poles.iter().any(|p| p.hit(q).is_some_and(|t| t < 1.0))
                    };
                    let visible = unoccluded(&probe) || inner == 0.0 && unoccluded(&pg);
                    let pixel = camera
                        .project(&(r_cg * pg))
                        .filter(|p| camera.contains(p, -2.0));
                    match (visible, pixel) {
                        (true, Some(p)) => {
                            run = Some(match run {
                                Some((first, _)) => (first, p),
                                None => (p, p),
                            })
                        }
                        _ => flush(&mut run),
                    }
                }
                flush(&mut run);
            }
        }
        Ok(out)
    }
}
