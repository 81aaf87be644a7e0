//! Overlays: the kept (green) and rejected (red) lines of a detection drawn over the raw frame, so a
//! user can see what calibration used. Lines are drawn as the curves they are in the raw image (each
//! undistorted segment sampled and distorted), two pixels wide.

use super::{raw_point, Detection};
use crate::geometry::Camera;
use crate::image::{Image, PixelFormat};

const KEPT: [u8; 3] = [40, 230, 60];
const REJECTED: [u8; 3] = [240, 40, 40];

/// An RGB8 copy of `frame` (any type) with the detection drawn on it.
pub fn draw_overlay(frame: &Image, camera: &Camera, detection: &Detection) -> Image {
    let gray = super::to_gray8(frame);
    let mut out = Image::new(frame.width, frame.height, PixelFormat::Rgb8);
    for (o, g) in out.data.chunks_mut(3).zip(&gray.data) {
        // Dimmed so the lines stand out.
        let v = (*g as u32 * 3 / 4) as u8;
        o.copy_from_slice(&[v, v, v]);
    }
    let (w, h) = (frame.width as i64, frame.height as i64);
    for line in &detection.lines {
        let colour = if line.plumb { KEPT } else { REJECTED };
        let steps = (line.segment.length() * 2.0).ceil().max(2.0) as usize;
        for k in 0..=steps {
            let Some(p) = raw_point(camera, &line.segment, k as f64 / steps as f64) else {
                continue;
            };
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (x, y) = (p.x.floor() as i64 + dx, p.y.floor() as i64 + dy);
                if x >= 0 && y >= 0 && x < w && y < h {
                    let i = (y * w + x) as usize * 3;
                    out.data[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }
    out
}
