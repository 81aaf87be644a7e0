//! The gradient kernel's CPU twin: 3x3 Sobel on an 8-bit gray image (the undistorted frame) and the
//! edge-pixel test, producing the list of edge pixels the voting kernel consumes, each as
//! `[x | y << 16, packed vote]` ([`pack_edge`]), the layout `shaders/gradient.wgsl` appends. Integer
//! arithmetic throughout: the twins find the same edge pixels with the same words, bit for bit (the
//! GPU's list comes in a different order).
//!
//! An edge pixel is an interior pixel whose squared Sobel magnitude reaches the threshold, is a
//! maximum along x (at least its left neighbour's, more than its right neighbour's; the first and last
//! columns count as 0) and whose gradient lies within the orientation band, `|gy| <= |gx| tan(band +
//! gate)`: plumb lines are near the image vertical, so their gradients are near horizontal.
//!
//! What an edge pixel votes with is measured more finely than the test (issue 12):
//! * **orientation** ([`orientation`], computed by the voting kernel and its twin, one invocation
//!   per edge, so a SIMD group of the gradient kernel does not run it for each of its few edge
//!   pixels): the sum of the Sobel vectors of the pixel and of the [`ORIENTATION_HALF_ROWS`]
//!   pixels above and below it in its column (interior rows only). On a slightly slanted edge the
//!   pixels form a staircase and a single 3x3 Sobel angle is 2-4 degrees off the line's normal (0 on a
//!   tread, steep on a riser), outside the vote gate; summed over five rows the staircase averages out
//!   (measured on 4x4-supersampled edges at 1-8 degrees of slant: 31-86% of 3x3 angles within 2.5
//!   degrees of the truth, 99% of the summed ones);
//! * **position** (in the edge word, [`edge_word`]): the sub-pixel offset along x of the magnitude's peak, from the parabola through the
//!   squared magnitudes at x-1, x, x+1, in sixteenths of a pixel, so a slanted edge's votes fall in one
//!   rho (or pencil) bin instead of being spread over the two either side of the staircase.

use rayon::prelude::*;

use super::hough::HoughParams;

/// Sobel rows either side of an edge pixel summed into its vote orientation.
pub const ORIENTATION_HALF_ROWS: usize = 2;
/// Bits of each gradient component in a packed edge (two's complement; a Sobel component of 8-bit
/// pixels is at most 1020 in size).
pub const ORIENTATION_BITS: u32 = 14;
/// Sub-pixel steps per pixel of a packed edge's x offset (its top four bits).
pub const SUBPIXEL_STEPS: i32 = 16;

const _: () = assert!(2 * ORIENTATION_BITS + SUBPIXEL_STEPS.trailing_zeros() == 32);

/// An edge pixel's packed word: its 3x3 gradient and sub-pixel offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeVote {
    /// 3x3 Sobel gradient, x.
    pub gx: i32,
    /// 3x3 Sobel gradient, y.
    pub gy: i32,
    /// Sub-pixel x offset of the edge in [`SUBPIXEL_STEPS`]ths of a pixel, `0..SUBPIXEL_STEPS`:
    /// the edge lies at `x + (sub + 0.5) / SUBPIXEL_STEPS - 0.5`.
    pub sub: u32,
}

impl EdgeVote {
    /// The sub-pixel x offset, pixels, in (-0.5, 0.5).
    #[inline]
    pub fn dx(&self) -> f32 {
        (self.sub as f32 + 0.5) / SUBPIXEL_STEPS as f32 - 0.5
    }
}

/// Packs an edge's vote: `gx` in bits 0-13, `gy` in bits 14-27 (two's complement), `sub` in bits
/// 28-31.
#[inline]
pub fn pack_edge(v: EdgeVote) -> u32 {
    let mask = (1u32 << ORIENTATION_BITS) - 1;
    (v.gx as u32 & mask)
        | ((v.gy as u32 & mask) << ORIENTATION_BITS)
        | (v.sub << (2 * ORIENTATION_BITS))
}

/// Unpacks an edge's vote.
#[inline]
pub fn unpack_edge(w: u32) -> EdgeVote {
    let shift = 32 - ORIENTATION_BITS;
    EdgeVote {
        gx: ((w << shift) as i32) >> shift,
        gy: ((w << (shift - ORIENTATION_BITS)) as i32) >> shift,
        sub: w >> (2 * ORIENTATION_BITS),
    }
}

/// The vote orientation of edge pixel (x, y) of `gray` (`width` x `height`): the sum of the Sobel
/// vectors of the pixel and the [`ORIENTATION_HALF_ROWS`] interior pixels above and below it.
/// Computed by the voting kernel and its twin ([`super::hough::vote_cpu`]), one per edge.
#[inline]
pub fn orientation(
    gray: &[u8],
    (width, height): (usize, usize),
    (x, y): (usize, usize),
) -> (i32, i32) {
    let (mut gx, mut gy) = (0, 0);
    let lo = y.saturating_sub(ORIENTATION_HALF_ROWS).max(1);
    let hi = (y + ORIENTATION_HALF_ROWS).min(height - 2);
    for yy in lo..=hi {
        let (sx, sy) = sobel_at(gray, width, x, yy);
        gx += sx;
        gy += sy;
    }
    (gx, gy)
}

/// The packed word of an edge pixel with 3x3 gradient (gx, gy) whose squared Sobel magnitudes at
/// x-1, x, x+1 are `left`, `m`, `right` (`m` the largest, `right` strictly smaller).
#[inline]
pub fn edge_word(gx: i32, gy: i32, (left, m, right): (i32, i32, i32)) -> EdgeVote {
    // Parabola vertex offset (right - left) / (2 (2m - left - right)), in [-1/2, 1/2] as
    // left <= m and right < m, stored as floor(SUBPIXEL_STEPS * (offset + 1/2)) (a non-negative
    // quotient, so integer division floors on both twins).
    let den = 2 * (2 * m - left - right);
    let sub = if den > 0 {
        ((SUBPIXEL_STEPS * (right - left) + (SUBPIXEL_STEPS / 2) * den) / den)
            .clamp(0, SUBPIXEL_STEPS - 1) as u32
    } else {
        (SUBPIXEL_STEPS / 2) as u32
    };
    EdgeVote { gx, gy, sub }
}

/// Sobel gradient at interior pixel (x, y) of `gray` (row-major, `width` wide).
#[inline]
pub fn sobel_at(gray: &[u8], width: usize, x: usize, y: usize) -> (i32, i32) {
    sobel_3x3(|dx, dy| gray[(y + dy - 1) * width + x + dx - 1])
}

/// The Sobel gradient of the 3x3 neighbourhood `p(dx, dy)` (`dx`, `dy` in 0..3, the pixel at
/// (1, 1)).
#[inline(always)]
pub fn sobel_3x3(p: impl Fn(usize, usize) -> u8) -> (i32, i32) {
    let p = |dx, dy| p(dx, dy) as i32;
    let gx = (p(2, 0) + 2 * p(2, 1) + p(2, 2)) - (p(0, 0) + 2 * p(0, 1) + p(0, 2));
    let gy = (p(0, 2) + 2 * p(1, 2) + p(2, 2)) - (p(0, 0) + 2 * p(1, 0) + p(2, 0));
    (gx, gy)
}

/// The edge test on a pixel with gradient (gx, gy) and squared magnitudes `m` (its own), `left` and
/// `right` (its neighbours'), against `p`'s threshold and band.
#[inline]
pub fn is_edge(gx: i32, gy: i32, m: i32, left: i32, right: i32, p: &HoughParams) -> bool {
    (m as f32) >= p.threshold2
        && m >= left
        && m > right
        && (gy.abs() as f32) <= (gx.abs() as f32) * p.tan_band
}

/// Edge pixels of rows `1..height-1`, in row-major order. Each row is done in vectorisable passes:
/// the vertical smoothing and difference of the three rows, then the Sobel pair, the squared
/// magnitude and the edge test.
pub fn edges_cpu(gray: &[u8], width: usize, height: usize, p: &HoughParams) -> Vec<[u32; 2]> {
    if width < 3 || height < 3 {
        return Vec::new();
    }
    let w = width;
    (1..height - 1)
        .into_par_iter()
        .fold(
            || (Vec::new(), vec![0i32; w], vec![0i32; w], vec![0i32; w]),
            |(mut out, mut smooth, mut diff, mut mag), y| {
                let top = &gray[(y - 1) * w..y * w];
                let mid = &gray[y * w..(y + 1) * w];
                let bot = &gray[(y + 1) * w..(y + 2) * w];
                for ((((s, d), &t), &m), &b) in smooth
                    .iter_mut()
                    .zip(diff.iter_mut())
                    .zip(top)
                    .zip(mid)
                    .zip(bot)
                {
                    *s = t as i32 + 2 * m as i32 + b as i32;
                    *d = b as i32 - t as i32;
                }
                // gx(x) = smooth[x+1] - smooth[x-1]; gy(x) = diff[x-1] + 2 diff[x] + diff[x+1].
                mag[0] = 0;
                mag[w - 1] = 0;
                for x in 1..w - 1 {
                    let gx = smooth[x + 1] - smooth[x - 1];
                    let gy = diff[x - 1] + 2 * diff[x] + diff[x + 1];
                    mag[x] = gx * gx + gy * gy;
                }
                for x in 1..w - 1 {
                    let m = mag[x];
                    if (m as f32) < p.threshold2 {
                        continue;
                    }
                    let gx = smooth[x + 1] - smooth[x - 1];
                    let gy = diff[x - 1] + 2 * diff[x] + diff[x + 1];
                    if is_edge(gx, gy, m, mag[x - 1], mag[x + 1], p) {
                        let v = edge_word(gx, gy, (mag[x - 1], m, mag[x + 1]));
                        out.push([x as u32 | (y as u32) << 16, pack_edge(v)]);
                    }
                }
                (out, smooth, diff, mag)
            },
        )
        .map(|(out, _, _, _)| out)
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        })
}
