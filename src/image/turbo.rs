//! JPEG through libjpeg-turbo (the opt-in `turbojpeg` feature): the codec OpenCV ships, with
//! its SIMD kernels, about 6x faster than the `image` crate's encoder and 1.2x faster than its decoder
//! on a 12 MP frame (README "Images").
//!
//! Decoding keeps the checks of the pure-Rust path: the header's size is checked against the budget
//! before anything frame-sized is allocated, the stream must run to its EOI ([`super::jpeg`]), and
//! anything libjpeg-turbo warns about (corrupt entropy data, a scan that ends early) is an error, never
//! a frame padded with grey. Streams it does not turn into 8-bit gray or RGB here (CMYK, YCCK,
//! lossless) and headers it cannot read go to the `image` crate's decoder, which keeps its own
//! messages for them.

use std::path::Path;

use turbojpeg::{Colorspace, Compressor, Decompressor, Subsamp};

use super::read::{check_size, ReadOptions};
use super::{frame_bytes, jpeg, try_resize, Image, PixelFormat};
use crate::error::{Error, Result};

/// JPEG quality of written files (as the `image` crate's default, which plumbline wrote before).
pub(super) const QUALITY: i32 = 75;
/// Most scans a progressive JPEG may have: real files have about ten; a hostile one with thousands of
/// tiny scans would make the decoder redo the whole frame for each.
const MAX_SCANS: u32 = 500;

/// Decodes a whole JPEG stream to 8-bit gray or RGB, or `Ok(None)` where the `image` crate's decoder
/// should take it (see the module docs). `path` names the file in errors.
pub(super) fn decode(stream: &[u8], path: &Path, options: &ReadOptions) -> Result<Option<Image>> {
    let mut d = Decompressor::new().map_err(|e| codec_error(path, "decoder", &e))?;
    let Ok(header) = d.read_header(stream) else {
        return Ok(None);
    };
    let (pixel, format) = match header.colorspace {
        Colorspace::Gray => (PixelFormat::Gray8, turbojpeg::PixelFormat::GRAY),
        Colorspace::YCbCr | Colorspace::RGB => (PixelFormat::Rgb8, turbojpeg::PixelFormat::RGB),
        _ => return Ok(None),
    };
    if header.is_lossless {
        return Ok(None);
    }
    let (Ok(w), Ok(h)) = (u32::try_from(header.width), u32::try_from(header.height)) else {
        return Ok(None);
    };
    check_size(path, w, h, options, || {
        image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(stream))
            .and_then(|mut d| image::ImageDecoder::orientation(&mut d))
            .ok()
    })?;
    jpeg::check_complete(stream)
        .map_err(|damage| Error::parse(path, format!("cannot decode: {}", damage.message())))?;
    let mut data = Vec::new();
    try_resize(
        &mut data,
        frame_bytes(w, h, pixel),
        &path.display().to_string(),
        || format!("its {w}x{h} {} pixels", pixel.name()),
    )?;
    d.set_scan_limit(MAX_SCANS)
        .map_err(|e| codec_error(path, "decoder", &e))?;
    let row = header.width * pixel.bytes_per_pixel() as usize;
    let image = turbojpeg::Image {
        pixels: &mut data[..],
        width: header.width,
        pitch: row,
        height: header.height,
        format,
    };
    d.decompress(stream, image).map_err(|e| {
        Error::parse(
            path,
            format!("cannot decode: the JPEG data is damaged ({})", message(&e)),
        )
    })?;
    Image::from_raw(w, h, pixel, data).map(Some)
}

/// Encodes 8-bit gray or RGB at [`QUALITY`], baseline, colour without chroma subsampling (4:4:4, as
/// plumbline wrote before). Other types are refused (the caller checks them first).
pub(super) fn encode(img: &Image, path: &Path) -> Result<Vec<u8>> {
    let (format, subsamp) = match img.format {
        PixelFormat::Gray8 => (turbojpeg::PixelFormat::GRAY, Subsamp::Gray),
        PixelFormat::Rgb8 => (turbojpeg::PixelFormat::RGB, Subsamp::None),
        other => {
            return Err(Error::invalid(
                path.display().to_string(),
                format!(
                    "JPEG holds 8-bit gray and RGB only, not {} pixels",
                    other.name()
                ),
            ))
        }
    };
    let mut c = Compressor::new().map_err(|e| codec_error(path, "encoder", &e))?;
    c.set_quality(QUALITY)
        .and_then(|()| c.set_subsamp(subsamp))
        .map_err(|e| codec_error(path, "encoder", &e))?;
    let image = turbojpeg::Image {
        pixels: &img.data[..],
        width: img.width as usize,
        pitch: img.row_bytes(),
        height: img.height as usize,
        format,
    };
    c.compress_to_vec(image).map_err(|e| {
        Error::invalid(
            path.display().to_string(),
            format!("cannot encode: {}", message(&e)),
        )
    })
}

/// libjpeg-turbo's message without the crate's `TurboJPEG error: ` prefix.
fn message(e: &turbojpeg::Error) -> String {
    let text = e.to_string();
    match text.strip_prefix("TurboJPEG error: ") {
        Some(rest) => rest.to_string(),
        None => text,
    }
}

/// A codec handle that could not be made (libjpeg-turbo out of memory).
fn codec_error(path: &Path, what: &str, e: &turbojpeg::Error) -> Error {
    Error::invalid(
        path.display().to_string(),
        format!("cannot start the JPEG {what}: {}", message(e)),
    )
}

#[cfg(test)]
mod tests {
    use super::super::{decode_image, encode_image};
    use super::*;

    /// A smooth frame with an edge (samples up to 226), `format` gray8 or rgb8.
    fn frame(format: PixelFormat) -> Image {
        let mut img = Image::new(96, 64, format);
        let c = format.channels() as usize;
        for (i, v) in img.data.iter_mut().enumerate() {
            let (p, ch) = (i / c, i % c);
            let (x, y) = (p % 96, p / 96);
            *v = (x + y / 2 + ch * 30 + if x > 50 { 40 } else { 0 }) as u8;
        }
        img
    }

    #[test]
    fn gray_and_rgb_round_trip_at_444() {
        for format in [PixelFormat::Gray8, PixelFormat::Rgb8] {
            let img = frame(format);
            let bytes = encode_image(&img, Path::new("x.jpg")).expect("encode");
            // Baseline (SOF0), every component sampled 1x1.
            let sof = bytes
                .windows(2)
                .position(|w| w == [0xff, 0xc0])
                .expect("SOF0");
            let comps = bytes[sof + 9] as usize;
            assert_eq!(comps, format.channels() as usize);
            for k in 0..comps {
                assert_eq!(bytes[sof + 11 + 3 * k], 0x11, "component {k} subsampled");
            }
            let back = decode_image(&bytes, "x.jpg", &ReadOptions::default()).expect("decode");
            assert_eq!((back.width, back.height, back.format), (96, 64, format));
            let worst = img
                .data
                .iter()
                .zip(&back.data)
                .map(|(a, b)| a.abs_diff(*b))
                .max();
            assert!(worst.is_some_and(|d| d < 40), "{worst:?}");
        }
    }

    #[test]
    fn a_scan_cut_and_closed_with_eoi_is_damaged_not_grey() {
        let bytes = encode_image(&frame(PixelFormat::Rgb8), Path::new("x.jpg")).expect("encode");
        let sos = bytes
            .windows(2)
            .rposition(|w| w == [0xff, 0xda])
            .expect("SOS");
        // The stream looks complete (it ends with EOI) but its scan stops half way.
        let mut cut = bytes[..(sos + bytes.len()) / 2].to_vec();
        if cut.last() == Some(&0xff) {
            cut.pop();
        }
        cut.extend_from_slice(&[0xff, 0xd9]);
        let e = decode_image(&cut, "cut.jpg", &ReadOptions::default())
            .expect_err("a cut scan")
            .to_string();
        assert!(
            e.starts_with("cut.jpg: cannot decode: the JPEG data is damaged ("),
            "{e}"
        );
    }
}
