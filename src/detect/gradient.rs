//! The gradient kernel's CPU twin: 3x3 Sobel on an 8-bit gray image (the undistorted frame), each
//! pixel's `(gx, gy)` packed as two little-endian `i16` in one `u32` (`gx` in the low half), the same
//! layout `shaders/gradient.wgsl` writes. Border pixels get 0. Integer arithmetic: the GPU and the CPU
//! agree bit for bit.

use rayon::prelude::*;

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

/// Sobel gradients of the whole image into `out` (one packed `u32` per pixel), in parallel over rows.
pub fn gradient_cpu_into(gray: &[u8], width: usize, height: usize, out: &mut Vec<u32>) {
    out.clear();
    out.resize(width * height, 0);
    if width < 3 || height < 3 {
        return;
    }
    out.par_chunks_mut(width)
        .enumerate()
        .skip(1)
        .take(height - 2)
        .for_each(|(y, row)| {
            for (x, g) in row.iter_mut().enumerate().take(width - 1).skip(1) {
                let (gx, gy) = sobel_at(gray, width, x, y);
                *g = pack_gradient(gx, gy);
            }
        });
}

/// Squared gradient magnitude of a packed pair.
#[inline]
pub fn magnitude_sq(g: u32) -> i32 {
    let (gx, gy) = unpack_gradient(g);
    gx * gx + gy * gy
}
