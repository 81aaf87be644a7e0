//! The gradient kernel's CPU twin: 3x3 Sobel on an 8-bit gray image (the undistorted frame) and the
//! edge-pixel test, producing the list of edge pixels the voting kernel consumes, each as
//! `[x | y << 16, gx | gy << 16]` (two's complement 16-bit halves), the layout
//! `shaders/gradient.wgsl` appends. Integer arithmetic throughout: the twins find the same edge pixels
//! bit for bit (the GPU's list comes in a different order).
//!
//! An edge pixel is an interior pixel whose squared Sobel magnitude reaches the threshold, is a
//! maximum along x (at least its left neighbour's, more than its right neighbour's; the first and last
//! columns count as 0) and whose gradient lies within the orientation band, `|gy| <= |gx| tan(band +
//! gate)`: plumb lines are near the image vertical, so their gradients are near horizontal.

use rayon::prelude::*;

use super::hough::HoughParams;

/// Packs a gradient pair.
#[inline]
pub fn pack_gradient(gx: i32, gy: i32) -> u32 {
    (gx as i16 as u16 as u32) | ((gy as i16 as u16 as u32) << 16)
}

/// Unpacks a gradient pair.
#[inline]
pub fn unpack_gradient(g: u32) -> (i32, i32) {
    (
        (g & 0xffff) as u16 as i16 as i32,
        (g >> 16) as u16 as i16 as i32,
    )
}

/// Sobel gradient at interior pixel (x, y) of `gray` (row-major, `width` wide).
#[inline]
pub fn sobel_at(gray: &[u8], width: usize, x: usize, y: usize) -> (i32, i32) {
    let p = |dx: usize, dy: usize| gray[(y + dy - 1) * width + x + dx - 1] as i32;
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
                        out.push([x as u32 | (y as u32) << 16, pack_gradient(gx, gy)]);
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
