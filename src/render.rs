//! A ray-traced test scene with known truth: a wall of vertical (plumb) stripes seen by a tilted,
//! distorted camera with a known `R_ic`, anti-aliased by supersampling, with optional noise.
//!
//! Every raw pixel is undistorted, turned into a ray, rotated into the geodetic frame
//! (`X_g = R_i R_ic X_c`, heading 0) and intersected with the wall `Y_g = distance`; the stripe
//! pattern depends on `X_g` only, so every stripe edge is a plumb line.

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::Result;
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
        let mut img = Image::new(camera.width, camera.height, format);
        let n = self.supersample.max(1);
        let max = format.max_value() as f64;
        let (c, b) = (
            format.channels() as usize,
            format.bytes_per_channel() as usize,
        );
        let row_bytes = img.row_bytes();
        img.data
            .par_chunks_mut(row_bytes)
            .enumerate()
            .for_each(|(y, row)| {
                // One generator per row, seeded from the frame seed: the same image on any thread count.
                let mut rng = Rng::new(seed ^ (y as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                let y = y as u32;
                for x in 0..camera.width {
                    let mut acc = 0.0;
                    for sy in 0..n {
                        for sx in 0..n {
                            let p = Vector2::new(
                                x as f64 - 0.5 + (sx as f64 + 0.5) / n as f64,
                                y as f64 - 0.5 + (sy as f64 + 0.5) / n as f64,
                            );
                            let d = r_gc * camera.ray(&p);
                            acc += if d.y > 0.0 {
                                let xg = d.x * self.distance / d.y;
                                let phase = (xg / self.period).rem_euclid(1.0);
                                if phase < 0.5 {
                                    self.levels.1
                                } else {
                                    self.levels.0
                                }
                            } else {
                                0.0
                            };
                        }
                    }
                    let v = acc / (n * n) as f64 * max + self.noise * rng.normal();
                    let v = v.round().clamp(0.0, max);
                    for ch in 0..c {
                        let off = (x as usize * c + ch) * b;
                        if b == 1 {
                            row[off] = v as u8;
                        } else {
                            row[off..off + 2].copy_from_slice(&(v as u16).to_le_bytes());
                        }
                    }
                }
            });
        Ok(img)
    }
}
