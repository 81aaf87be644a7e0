//! The CPU twin's per-span map: output pixel -> raw input pixel for [`SPAN`] pixels of a row at
//! once, the homography (eq. 11 inverted) then the lens model, in a float type of the caller's
//! choice. In `f32` it is the GPU kernel's arithmetic (`shaders/warp.wgsl`), which the 8-bit warp
//! uses; in `f64` it holds 16-bit samples to their last level (an `f32` position 4000 px from the
//! origin is only good to 2^-12 px, and a full-contrast 16-bit edge moves 16 levels per 2^-12 px).
//!
//! Every operation is an IEEE one in a fixed order (no fused multiply-adds, no libm call: the
//! `f64` arctangent is [`atan_nonneg_f64`], square roots are exact), so every build and platform
//! computes the same positions.

use std::ops::{Add, Div, Mul, Sub};

use super::{WarpMap, MODEL_EQUIDISTANT, MODEL_RADTAN};

/// Output pixels whose source coordinates are computed together (a vectorisable pass), then sampled.
pub(super) const SPAN: usize = 64;

/// The float types a span is mapped in: `f32` (the GPU kernel's) and `f64`.
pub(super) trait Real:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
{
    const ZERO: Self;
    const ONE: Self;
    const TWO: Self;
    const FOUR: Self;
    const NAN: Self;
    /// The radius under which the equidistant model's `theta_d / r` is taken as 1.
    const TINY: Self;
    /// `v` in this type, the largest finite value where `v` is over it.
    fn of(v: f64) -> Self;
    /// Pixel index `i` (exact below 2^24 in f32).
    fn index(i: usize) -> Self;
    fn sqrt(self) -> Self;
    /// `atan(self)` for `self >= 0`.
    fn atan_nonneg(self) -> Self;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const TWO: Self = 2.0;
    const FOUR: Self = 4.0;
    const NAN: Self = f32::NAN;
    const TINY: Self = 1e-8;
    #[inline(always)]
    fn of(v: f64) -> Self {
        v.min(f32::MAX as f64) as f32
    }
    #[inline(always)]
    fn index(i: usize) -> Self {
        i as f32
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    #[inline(always)]
    fn atan_nonneg(self) -> Self {
        atan_nonneg_f32(self)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const TWO: Self = 2.0;
    const FOUR: Self = 4.0;
    const NAN: Self = f64::NAN;
    const TINY: Self = 1e-8;
    #[inline(always)]
    fn of(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn index(i: usize) -> Self {
        i as f64
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn atan_nonneg(self) -> Self {
        atan_nonneg_f64(self)
    }
}

/// `atan(x)` for `x >= 0` in f32 as the warp kernel computes it (`atan_nonneg` in
/// `shaders/warp.wgsl`): a degree-8 polynomial in `x^2` on [0, 1] (error 1.1e-7 rad in f32), and
/// `pi/2 - atan(1/x)` beyond (WGSL's own `atan` may be 4096 ulp off).
#[inline(always)]
pub fn atan_nonneg_f32(x: f32) -> f32 {
    let inv = x > 1.0;
    let t = if inv { 1.0 / x } else { x };
    let t2 = t * t;
    let mut p = ATAN_POLY[8];
    for k in (0..8).rev() {
        p = p * t2 + ATAN_POLY[k];
    }
    let a = t * p;
    if inv {
        std::f32::consts::FRAC_PI_2 - a
    } else {
        a
    }
}

/// Coefficients of `atan(x) / x` as a polynomial in `x^2` on [0, 1] (least squares on Chebyshev
/// nodes), lowest first; the same numbers as `shaders/warp.wgsl`.
pub const ATAN_POLY: [f32; 9] = [
    0.999_999_9,
    -0.333_326_58,
    0.199_865_36,
    -0.141_643_17,
    0.105_072_595,
    -0.072_478_25,
    0.039_898_083,
    -0.014_457_785,
    0.002_468_016,
];

/// Terms of the arctangent's series [`atan_nonneg_f64`] sums (`z^(2k+1) / (2k+1)` for
/// `k < ATAN_TERMS`): with `z <= tan(pi/16) = 0.199`, the first term left out is under 1e-18.
const ATAN_TERMS: usize = 13;

/// `atan(x)` for `x >= 0` in f64 to a few ulp, from IEEE operations only (a libm `atan` may differ
/// in its last bit between platforms, and the CPU twin's bytes must not): `pi/2 - atan(1/x)` above
/// 1, two argument halvings `atan(t) = 2 atan(t / (1 + sqrt(1 + t^2)))` down to `tan(pi/16)`, then
/// the alternating series.
#[inline(always)]
pub fn atan_nonneg_f64(x: f64) -> f64 {
    let inv = x > 1.0;
    let mut t = if inv { 1.0 / x } else { x };
    for _ in 0..2 {
        t = t / (1.0 + (1.0 + t * t).sqrt());
    }
    let t2 = t * t;
    // atan(t) / t = 1 - t^2/3 + t^4/5 - ..., by Horner's rule.
    let mut p = 1.0 / (2 * ATAN_TERMS - 1) as f64;
    for k in (0..ATAN_TERMS - 1).rev() {
        p = 1.0 / (2 * k + 1) as f64 - t2 * p;
    }
    let a = 4.0 * t * p;
    if inv {
        std::f64::consts::FRAC_PI_2 - a
    } else {
        a
    }
}

/// The lens model in the span's float type.
#[derive(Clone, Copy)]
struct LensAt<T> {
    /// fx, fy, cx, cy.
    cam: [T; 4],
    kind: u32,
    coefficients: [T; 8],
    max_r2: T,
}

/// The map in the span's float type: `f32` as the GPU kernel evaluates it, or `f64`.
#[derive(Clone, Copy)]
pub(super) struct MapAt<T> {
    inv: [[T; 3]; 3],
    lens: Option<LensAt<T>>,
}

impl<T: Real> MapAt<T> {
    pub(super) fn new(map: &WarpMap) -> Self {
        let m = map.inverse;
        MapAt {
            inv: [0, 1, 2].map(|i| [T::of(m[(i, 0)]), T::of(m[(i, 1)]), T::of(m[(i, 2)])]),
            lens: map.lens.map(|l| LensAt {
                cam: [l.fx, l.fy, l.cx, l.cy].map(T::of),
                kind: l.kind(),
                coefficients: l.kernel_coefficients().map(T::of),
                max_r2: T::of(l.max_r2),
            }),
        }
    }

    /// Source coordinates of output pixels `x0 .. x0 + n` of row `y`; NaN where there is none.
    /// The lens model is chosen once per span, not per pixel.
    #[inline(always)]
    pub(super) fn span(&self, x0: usize, y: T, sx: &mut [T; SPAN], sy: &mut [T; SPAN]) {
        let [r0, r1, r2] = self.inv;
        let (b0, b1, b2) = (r0[1] * y + r0[2], r1[1] * y + r1[2], r2[1] * y + r2[2]);
        for i in 0..SPAN {
            let x = T::index(x0 + i);
            let qz = r2[0] * x + b2;
            let inv_z = if qz > T::ZERO { T::ONE / qz } else { T::NAN };
            sx[i] = (r0[0] * x + b0) * inv_z;
            sy[i] = (r1[0] * x + b1) * inv_z;
        }
        let Some(l) = self.lens else {
            return;
        };
        let [fx, fy, cx, cy] = l.cam;
        let (ifx, ify) = (T::ONE / fx, T::ONE / fy);
        let k = l.coefficients;
        let (one, two) = (T::ONE, T::TWO);
        match l.kind {
            MODEL_RADTAN => {
                let [k1, k2, p1, p2, k3, k4, k5, k6] = k;
                for i in 0..SPAN {
                    let nx = (sx[i] - cx) * ifx;
                    let ny = (sy[i] - cy) * ify;
                    let r2 = nx * nx + ny * ny;
                    let a = one + r2 * (k1 + r2 * (k2 + r2 * k3));
                    let b = one + r2 * (k4 + r2 * (k5 + r2 * k6));
                    let f = a / b;
                    let dx = nx * f + two * p1 * nx * ny + p2 * (r2 + two * nx * nx);
                    let dy = ny * f + p1 * (r2 + two * ny * ny) + two * p2 * nx * ny;
                    // Beyond the model's reach (and for NaN) there is no source.
                    let ok = r2 <= l.max_r2;
                    sx[i] = if ok { dx * fx + cx } else { T::NAN };
                    sy[i] = if ok { dy * fy + cy } else { T::NAN };
                }
            }
            MODEL_EQUIDISTANT => {
                let [k1, k2, k3, k4, ..] = k;
                for i in 0..SPAN {
                    let nx = (sx[i] - cx) * ifx;
                    let ny = (sy[i] - cy) * ify;
                    let r2 = nx * nx + ny * ny;
                    let r = r2.sqrt();
                    let theta = r.atan_nonneg();
                    let t2 = theta * theta;
                    let theta_d = theta * (one + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                    // theta_d / r -> 1 at the centre.
                    let s = if r > T::TINY { theta_d / r } else { one };
                    let ok = r2 <= l.max_r2;
                    sx[i] = if ok { nx * s * fx + cx } else { T::NAN };
                    sy[i] = if ok { ny * s * fy + cy } else { T::NAN };
                }
            }
            _ => {
                let lambda = k[0];
                for i in 0..SPAN {
                    let nx = (sx[i] - cx) * ifx;
                    let ny = (sy[i] - cy) * ify;
                    let disc = one - T::FOUR * lambda * (nx * nx + ny * ny);
                    // sqrt of a negative discriminant is NaN, which marks "no source".
                    let k = two / (one + disc.sqrt());
                    sx[i] = nx * k * fx + cx;
                    sy[i] = ny * k * fy + cy;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The f64 arctangent against libm's over [0, 1e6], and at its seams (1, the halvings' ends).
    #[test]
    fn the_f64_arctangent_is_within_a_few_ulp_of_libm() {
        let mut worst = 0.0f64;
        let mut x = 0.0f64;
        while x < 1e6 {
            let (got, want) = (atan_nonneg_f64(x), x.atan());
            worst = worst.max((got - want).abs() / want.abs().max(f64::MIN_POSITIVE));
            x = if x < 1e-3 {
                x + 1e-6
            } else {
                x * 1.0007 + 1e-9
            };
        }
        for x in [
            0.0,
            1.0,
            0.414_213_562_373_095,
            0.198_912_367_379_658,
            1e300,
        ] {
            let (got, want) = (atan_nonneg_f64(x), x.atan());
            worst = worst.max((got - want).abs() / want.abs().max(f64::MIN_POSITIVE));
        }
        assert!(worst < 8.0 * f64::EPSILON, "relative error {worst:e}");
    }
}
