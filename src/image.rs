//! Frames in memory and on disk: a plain row-major pixel buffer that keeps its pixel type, and PNG /
//! JPEG / TIFF / PNM decoding and encoding with size limits and clear errors.
//!
//! Samples are stored tightly packed, row after row; 16-bit samples are little-endian. The supported
//! types are 8- and 16-bit gray, gray+alpha, RGB and RGBA; everything else (float, palette kept as
//! such, ...) is refused by name.

use std::io::Cursor;
use std::path::Path;

use image::{DynamicImage, ImageBuffer, ImageFormat, ImageReader, Limits};

use crate::error::{Error, Result};
use crate::io::write_atomic;

/// Largest accepted image side in pixels.
pub const MAX_IMAGE_SIDE: u32 = 1 << 16;
/// Largest decoded image accepted, bytes (a 50 MP RGBA16 frame is 400 MB).
pub const MAX_IMAGE_BYTES: u64 = 4 << 30;

/// The pixel types plumbline keeps through a warp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// 8-bit gray.
    Gray8,
    /// 8-bit gray + alpha.
    GrayAlpha8,
    /// 8-bit RGB.
    Rgb8,
    /// 8-bit RGBA.
    Rgba8,
    /// 16-bit gray.
    Gray16,
    /// 16-bit gray + alpha.
    GrayAlpha16,
    /// 16-bit RGB.
    Rgb16,
    /// 16-bit RGBA.
    Rgba16,
}

impl PixelFormat {
    /// Samples per pixel.
    pub fn channels(self) -> u32 {
        match self {
            PixelFormat::Gray8 | PixelFormat::Gray16 => 1,
            PixelFormat::GrayAlpha8 | PixelFormat::GrayAlpha16 => 2,
            PixelFormat::Rgb8 | PixelFormat::Rgb16 => 3,
            PixelFormat::Rgba8 | PixelFormat::Rgba16 => 4,
        }
    }

    /// Bytes per sample (1 or 2).
    pub fn bytes_per_channel(self) -> u32 {
        match self {
            PixelFormat::Gray8
            | PixelFormat::GrayAlpha8
            | PixelFormat::Rgb8
            | PixelFormat::Rgba8 => 1,
            _ => 2,
        }
    }

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> u32 {
        self.channels() * self.bytes_per_channel()
    }

    /// Largest sample value.
    pub fn max_value(self) -> f32 {
        if self.bytes_per_channel() == 1 {
            255.0
        } else {
            65535.0
        }
    }

    /// A short name (`rgb8`, `gray16`, ...).
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Gray8 => "gray8",
            PixelFormat::GrayAlpha8 => "gray-alpha8",
            PixelFormat::Rgb8 => "rgb8",
            PixelFormat::Rgba8 => "rgba8",
            PixelFormat::Gray16 => "gray16",
            PixelFormat::GrayAlpha16 => "gray-alpha16",
            PixelFormat::Rgb16 => "rgb16",
            PixelFormat::Rgba16 => "rgba16",
        }
    }
}

/// A frame: size, pixel type and tightly packed samples.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel type.
    pub format: PixelFormat,
    /// Samples, row-major, tightly packed, 16-bit ones little-endian.
    pub data: Vec<u8>,
}

impl Image {
    /// A black frame.
    pub fn new(width: u32, height: u32, format: PixelFormat) -> Self {
        Image {
            width,
            height,
            format,
            data: vec![0; width as usize * height as usize * format.bytes_per_pixel() as usize],
        }
    }

    /// Wraps samples; checks the length.
    pub fn from_raw(width: u32, height: u32, format: PixelFormat, data: Vec<u8>) -> Result<Self> {
        let expected = width as usize * height as usize * format.bytes_per_pixel() as usize;
        if data.len() != expected {
            return Err(Error::invalid(
                "image buffer",
                format!(
                    "{}x{} {} needs {expected} bytes, got {}",
                    width,
                    height,
                    format.name(),
                    data.len()
                ),
            ));
        }
        Ok(Image {
            width,
            height,
            format,
            data,
        })
    }

    /// Bytes per row.
    pub fn row_bytes(&self) -> usize {
        self.width as usize * self.format.bytes_per_pixel() as usize
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Sample `c` of pixel (x, y) as a float.
    pub fn sample(&self, x: u32, y: u32, c: u32) -> f32 {
        let bpc = self.format.bytes_per_channel() as usize;
        let off = y as usize * self.row_bytes()
            + (x as usize * self.format.channels() as usize + c as usize) * bpc;
        if bpc == 1 {
            self.data[off] as f32
        } else {
            u16::from_le_bytes([self.data[off], self.data[off + 1]]) as f32
        }
    }

    /// Reshapes this image in place to `width x height x format`, reusing its allocation.
    pub fn reshape(&mut self, width: u32, height: u32, format: PixelFormat) {
        self.width = width;
        self.height = height;
        self.format = format;
        self.data.resize(
            width as usize * height as usize * format.bytes_per_pixel() as usize,
            0,
        );
    }

    /// Converts a decoded image, keeping its type; other types are refused.
    pub fn from_dynamic(img: DynamicImage, name: &str) -> Result<Self> {
        let (w, h) = (img.width(), img.height());
        let words = |v: Vec<u16>| -> Vec<u8> { v.iter().flat_map(|s| s.to_le_bytes()).collect() };
        let (format, data) = match img {
            DynamicImage::ImageLuma8(b) => (PixelFormat::Gray8, b.into_raw()),
            DynamicImage::ImageLumaA8(b) => (PixelFormat::GrayAlpha8, b.into_raw()),
            DynamicImage::ImageRgb8(b) => (PixelFormat::Rgb8, b.into_raw()),
            DynamicImage::ImageRgba8(b) => (PixelFormat::Rgba8, b.into_raw()),
            DynamicImage::ImageLuma16(b) => (PixelFormat::Gray16, words(b.into_raw())),
            DynamicImage::ImageLumaA16(b) => (PixelFormat::GrayAlpha16, words(b.into_raw())),
            DynamicImage::ImageRgb16(b) => (PixelFormat::Rgb16, words(b.into_raw())),
            DynamicImage::ImageRgba16(b) => (PixelFormat::Rgba16, words(b.into_raw())),
            other => {
                return Err(Error::invalid(
                    name,
                    format!(
                        "unsupported pixel type {:?}: plumbline handles 8- and 16-bit gray, gray+alpha, RGB \
                         and RGBA",
                        other.color()
                    ),
                ))
            }
        };
        Image::from_raw(w, h, format, data)
    }

    /// Converts to the `image` crate's type for encoding.
    pub fn to_dynamic(&self) -> Result<DynamicImage> {
        let (w, h) = (self.width, self.height);
        let bad = || Error::invalid("image buffer", "size does not match its samples");
        let words = || -> Vec<u16> {
            self.data
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
                .collect()
        };
        let d = self.data.clone();
        Ok(match self.format {
            PixelFormat::Gray8 => {
                DynamicImage::ImageLuma8(ImageBuffer::from_raw(w, h, d).ok_or_else(bad)?)
            }
            PixelFormat::GrayAlpha8 => {
                DynamicImage::ImageLumaA8(ImageBuffer::from_raw(w, h, d).ok_or_else(bad)?)
            }
            PixelFormat::Rgb8 => {
                DynamicImage::ImageRgb8(ImageBuffer::from_raw(w, h, d).ok_or_else(bad)?)
            }
            PixelFormat::Rgba8 => {
                DynamicImage::ImageRgba8(ImageBuffer::from_raw(w, h, d).ok_or_else(bad)?)
            }
            PixelFormat::Gray16 => {
                DynamicImage::ImageLuma16(ImageBuffer::from_raw(w, h, words()).ok_or_else(bad)?)
            }
            PixelFormat::GrayAlpha16 => {
                DynamicImage::ImageLumaA16(ImageBuffer::from_raw(w, h, words()).ok_or_else(bad)?)
            }
            PixelFormat::Rgb16 => {
                DynamicImage::ImageRgb16(ImageBuffer::from_raw(w, h, words()).ok_or_else(bad)?)
            }
            PixelFormat::Rgba16 => {
                DynamicImage::ImageRgba16(ImageBuffer::from_raw(w, h, words()).ok_or_else(bad)?)
            }
        })
    }
}

/// Decodes an image file (PNG, JPEG, TIFF, PNM; the format is sniffed from the content), refusing
/// sizes beyond [`MAX_IMAGE_SIDE`] / [`MAX_IMAGE_BYTES`] before allocating.
pub fn read_image(path: &Path) -> Result<Image> {
    let name = path.display().to_string();
    let reader = ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    if reader.format().is_none() {
        return Err(Error::parse(
            path,
            "not a recognised image (PNG, JPEG, TIFF or PNM expected)",
        ));
    }
    let mut reader = reader;
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_BYTES);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| Error::parse(path, format!("cannot decode image: {e}")))?;
    if img.width() == 0 || img.height() == 0 {
        return Err(Error::parse(path, "image has zero width or height"));
    }
    Image::from_dynamic(img, &name)
}

/// The file format for an output path, from its extension.
pub fn format_for_path(path: &Path) -> Result<ImageFormat> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "png" => Ok(ImageFormat::Png),
        "jpg" | "jpeg" => Ok(ImageFormat::Jpeg),
        "tif" | "tiff" => Ok(ImageFormat::Tiff),
        "pnm" | "pgm" | "ppm" | "pbm" | "pam" => Ok(ImageFormat::Pnm),
        _ => Err(Error::invalid(
            path.display().to_string(),
            "output extension must be .png, .jpg, .tif or .pnm/.pgm/.ppm",
        )),
    }
}

/// Encodes to memory in the format named by `path`'s extension, checking the format can hold the
/// pixel type.
pub fn encode_image(img: &Image, path: &Path) -> Result<Vec<u8>> {
    let format = format_for_path(path)?;
    let ok = match format {
        ImageFormat::Jpeg => matches!(img.format, PixelFormat::Gray8 | PixelFormat::Rgb8),
        ImageFormat::Pnm => !matches!(
            img.format,
            PixelFormat::GrayAlpha8 | PixelFormat::GrayAlpha16
        ),
        _ => true,
    };
    if !ok {
        return Err(Error::invalid(
            path.display().to_string(),
            format!(
                "{:?} cannot hold {} pixels without changing their type; use .png or .tif",
                format,
                img.format.name()
            ),
        ));
    }
    let mut buf = Cursor::new(Vec::new());
    img.to_dynamic()?
        .write_to(&mut buf, format)
        .map_err(|e| Error::invalid(path.display().to_string(), format!("cannot encode: {e}")))?;
    Ok(buf.into_inner())
}

/// Encodes and writes an image atomically (whole or not at all).
pub fn write_image(img: &Image, path: &Path) -> Result<()> {
    let bytes = encode_image(img, path)?;
    write_atomic(path, &bytes)
}
