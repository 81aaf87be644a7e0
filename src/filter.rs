//! Image filters shared by the scene renderer and the chessboard detector.

use rayon::prelude::*;

/// Separable Gaussian blur of a plane in place (edges clamped).
pub fn gaussian_blur(plane: &mut [f64], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / sum).collect();
    let mut tmp = vec![0.0f64; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let src = &plane[y * w..(y + 1) * w];
        for (x, v) in row.iter_mut().enumerate() {
            *v = kernel
                .iter()
                .enumerate()
                .map(|(k, kv)| {
                    let xi = (x as isize + k as isize - radius).clamp(0, w as isize - 1) as usize;
                    kv * src[xi]
                })
                .sum();
        }
    });
    plane.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, v) in row.iter_mut().enumerate() {
            *v = kernel
                .iter()
                .enumerate()
                .map(|(k, kv)| {
                    let yi = (y as isize + k as isize - radius).clamp(0, h as isize - 1) as usize;
                    kv * tmp[yi * w + x]
                })
                .sum();
        }
    });
}
