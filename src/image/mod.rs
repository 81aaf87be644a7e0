//! Frames in memory and on disk: a plain row-major pixel buffer that keeps its pixel type, and PNG /
//! JPEG / TIFF / PNM decoding and encoding with size limits and clear errors.
//!
//! Samples are stored tightly packed, row after row; 16-bit samples are little-endian. The supported
//! types are 8- and 16-bit gray, gray+alpha, RGB and RGBA; everything else (float, palette kept as
//! such, ...) is refused by name.
//!
//! Reading ([`read_image`], [`read_image_with`], [`decode_image`]) refuses, with one line naming the
//! file: anything that is not a regular file (without blocking on a FIFO), data that ends early
//! (truncated files, including JPEGs whose decoder would pad them silently), frames whose header
//! claims more pixels than the budget of [`ReadOptions`] or a size other than the one expected, all
//! before the frame is allocated; a frame buffer that cannot be allocated is an error, not an abort.
//! Writing ([`write_image`]) picks the format from the extension and refuses a pixel type the format
//! cannot hold rather than converting it.
//!
//! Codecs: JPEG by libjpeg-turbo with the opt-in `turbojpeg` feature (`turbo`), otherwise by the
//! `image` crate (zune-jpeg decoding, its own encoder); PNG by the `png` crate, written with its fast
//! `fdeflate` compression and adaptive filtering ([`PNG_COMPRESSION`], [`PNG_FILTER`]); TIFF by the
//! `tiff` crate; binary 8- and 16-bit PGM/PPM by plumbline itself both ways (`pnm`: read straight
//! into the frame, written from it without a copy, [`encode_file`]), other PNM kinds read by the
//! `image` crate.

use image::{DynamicImage, ImageBuffer};

use crate::error::{Error, Result};

mod exif_dirs;
mod jpeg;
mod jpeg_entropy;
pub mod metadata;
mod pnm;
mod read;
mod tiff;
#[cfg(feature = "turbojpeg")]
mod turbo;
mod write;

pub use metadata::{decode_metadata, read_metadata, Metadata};
pub(crate) use read::megapixels;
pub use read::{
    decode_image, is_still_image, read_image, read_image_with, ReadOptions, DEFAULT_MAX_MEGAPIXELS,
};
pub use write::{
    check_output_fits, check_output_type, encode_file, encode_file_with, encode_image,
    format_for_path, write_image, write_image_with, Encoded, MAX_JPEG_SIDE, PNG_COMPRESSION,
    PNG_FILTER,
};

/// Largest accepted image side in pixels.
pub const MAX_IMAGE_SIDE: u32 = 1 << 16;
/// Largest decoded image accepted, bytes, whatever the pixel budget (a 50 MP RGBA16 frame is 400 MB).
pub const MAX_IMAGE_BYTES: u64 = 4 << 30;

/// The error for a photo given twice ([`picture_hash`] equal): `first` and `again` as one.
pub(crate) fn photo_given_twice(first: &std::path::Path, again: &std::path::Path) -> Error {
    Error::invalid(
        format!("{} and {}", first.display(), again.display()),
        "one photo given twice (the same pixels, in files that differ in metadata or coding); as \
         two views it would weigh twice in the fit: give each photo once",
    )
}

/// A 64-bit hash of a frame's pixel type, size and samples (a multiply-xor over 8-byte words,
/// about 10 GB/s), telling two files of the same picture (another coding, other metadata) apart
/// from two pictures: `detect` and `calibrate-camera` refuse a photo given twice by it.
pub fn picture_hash(img: &Image) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mix = |h: u64, w: u64| (h ^ w).wrapping_mul(PRIME).rotate_left(29);
    let mut h = mix(
        0xcbf2_9ce4_8422_2325,
        u64::from(img.width) << 32 | u64::from(img.height),
    );
    h = mix(
        h,
        img.format.bytes_per_pixel() as u64 | (img.format.channels() as u64) << 8,
    );
    let words = img.data.chunks_exact(8);
    let rest = words.remainder();
    for w in words {
        h = mix(
            h,
            u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]),
        );
    }
    for &b in rest {
        h = mix(h, u64::from(b));
    }
    h
}

/// Bytes of a `width x height` frame of `format` (exact, whatever the platform's `usize`).
fn frame_bytes(width: u32, height: u32, format: PixelFormat) -> u128 {
    width as u128 * height as u128 * format.bytes_per_pixel() as u128
}

/// The error for a frame buffer of `bytes` that could not be allocated: `"{context}: cannot allocate
/// N MB for {what}"`.
fn alloc_error(context: &str, bytes: u128, what: String) -> Error {
    Error::invalid(
        context,
        format!(
            "cannot allocate {} MB for {what}",
            bytes.div_ceil(1_000_000)
        ),
    )
}

/// `len` zero bytes from the allocator's zeroed path, or `None` if they cannot be had. A frame-sized
/// request is fresh pages from the system, zero without anyone writing them, so a new frame costs no
/// memset on one thread: its pages are first touched where it is filled (by the warp's threads). A
/// 12 MP RGB8 `Corrector::correct` into a new image took 85-87 ms with `vec![0; n]`-style zeroing
/// against 54-60 ms into a reused one.
fn zeroed(len: usize) -> Option<Vec<u8>> {
    let layout = std::alloc::Layout::array::<u8>(len).ok()?;
    if layout.size() == 0 {
        return Some(Vec::new());
    }
    // SAFETY: the layout has a non-zero size; `alloc_zeroed` returns null or a block of `len`
    // initialised (zero) bytes aligned for `u8` from the global allocator, which is the allocator
    // `Vec<u8>` frees with, so the vector owns exactly that block (length and capacity `len`).
    unsafe {
        let ptr = std::alloc::alloc_zeroed(layout);
        if ptr.is_null() {
            return None;
        }
        advise_huge_pages(ptr, len);
        Some(Vec::from_raw_parts(ptr, len, len))
    }
}

/// Buffers at least this large ask for transparent huge pages.
const HUGE_PAGE_MIN_BYTES: usize = 4 << 20;

/// Asks Linux to back the whole pages of a large fresh buffer (`len` bytes at `ptr`, allocated and
/// not yet written) with transparent huge pages, where the system allows them on request (its
/// default `madvise` mode). A 12 MP RGB8 frame then takes about 20 page faults instead of 9000 when
/// it is first written. Only advice: a refusal changes nothing, so its result is ignored.
#[cfg(target_os = "linux")]
pub(crate) fn advise_huge_pages(ptr: *mut u8, len: usize) {
    const PAGE: usize = 4096;
    if len < HUGE_PAGE_MIN_BYTES {
        return;
    }
    let start = (ptr as usize).next_multiple_of(PAGE);
    let end = (ptr as usize + len) / PAGE * PAGE;
    if end > start {
        // SAFETY: MADV_HUGEPAGE only changes how the kernel backs pages, never their contents or
        // permissions (on a range that is not mapped it fails with ENOMEM); `[start, end)` is page
        // aligned and lies inside the caller's allocation.
        unsafe {
            libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
pub(crate) fn advise_huge_pages(_ptr: *mut u8, _len: usize) {}

/// Grows `data` to `bytes` (new bytes zero) without aborting when memory runs out: the allocation is
/// fallible ([`Vec::try_reserve_exact`]) and a failure is an error naming `context` and `what`. When
/// the capacity suffices nothing is allocated.
fn try_resize(
    data: &mut Vec<u8>,
    bytes: u128,
    context: &str,
    what: impl FnOnce() -> String,
) -> Result<()> {
    let Ok(len) = usize::try_from(bytes) else {
        return Err(alloc_error(context, bytes, what()));
    };
    if data.capacity() == 0 && len > 0 {
        // A fresh buffer comes zeroed from the allocator (no write of its own: see `zeroed`).
        *data = zeroed(len).ok_or_else(|| alloc_error(context, bytes, what()))?;
        return Ok(());
    }
    if len > data.len() && data.try_reserve_exact(len - data.len()).is_err() {
        return Err(alloc_error(context, bytes, what()));
    }
    data.resize(len, 0);
    Ok(())
}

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
    /// Every pixel type, 8-bit ones first.
    pub const ALL: [PixelFormat; 8] = [
        PixelFormat::Gray8,
        PixelFormat::GrayAlpha8,
        PixelFormat::Rgb8,
        PixelFormat::Rgba8,
        PixelFormat::Gray16,
        PixelFormat::GrayAlpha16,
        PixelFormat::Rgb16,
        PixelFormat::Rgba16,
    ];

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

/// A frame's samples borrowed from elsewhere (a numpy array, a caller's buffer): [`Image`]'s layout
/// (row-major, tightly packed, 16-bit samples little-endian) without owning it, so such a frame is
/// levelled or searched without a copy. `&Image` converts into it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageView<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel type.
    pub format: PixelFormat,
    /// Samples, as [`Image::data`].
    pub data: &'a [u8],
}

/// A writable frame borrowed from elsewhere (a caller's output buffer): [`Image`]'s layout.
#[derive(Debug, PartialEq, Eq)]
pub struct ImageViewMut<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel type.
    pub format: PixelFormat,
    /// Samples, as [`Image::data`].
    pub data: &'a mut [u8],
}

/// The bytes a `width` x `height` frame of `format` needs, checked against a buffer's length.
fn check_view_len(width: u32, height: u32, format: PixelFormat, len: usize) -> Result<()> {
    let expected = frame_bytes(width, height, format);
    if len as u128 != expected {
        return Err(Error::invalid(
            "image buffer",
            format!(
                "holds {len} bytes, but a {width}x{height} {} frame needs {expected}",
                format.name()
            ),
        ));
    }
    Ok(())
}

impl<'a> ImageView<'a> {
    /// A view of `data` as a `width` x `height` frame of `format`; refused unless `data` holds
    /// exactly its samples.
    pub fn new(width: u32, height: u32, format: PixelFormat, data: &'a [u8]) -> Result<Self> {
        check_view_len(width, height, format, data.len())?;
        Ok(ImageView {
            width,
            height,
            format,
            data,
        })
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Refuses a view (its fields are public, and `&Image` converts without a check) whose buffer
    /// does not hold exactly its samples: what [`ImageView::new`] checks.
    pub fn check(&self) -> Result<()> {
        check_view_len(self.width, self.height, self.format, self.data.len())
    }

    /// An owned copy.
    pub fn to_image(&self) -> Image {
        Image {
            width: self.width,
            height: self.height,
            format: self.format,
            data: self.data.to_vec(),
        }
    }
}

impl<'a> ImageViewMut<'a> {
    /// A writable view of `data` as a `width` x `height` frame of `format`; refused unless `data`
    /// holds exactly its samples.
    pub fn new(width: u32, height: u32, format: PixelFormat, data: &'a mut [u8]) -> Result<Self> {
        check_view_len(width, height, format, data.len())?;
        Ok(ImageViewMut {
            width,
            height,
            format,
            data,
        })
    }

    /// Refuses a view whose buffer does not hold exactly its samples ([`ImageView::check`]).
    pub fn check(&self) -> Result<()> {
        check_view_len(self.width, self.height, self.format, self.data.len())
    }
}

impl<'a> From<&'a Image> for ImageView<'a> {
    fn from(img: &'a Image) -> Self {
        img.view()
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
    /// The frame as a borrowed view.
    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            width: self.width,
            height: self.height,
            format: self.format,
            data: &self.data,
        }
    }

    /// The frame as a writable borrowed view (its size and type fixed).
    pub fn view_mut(&mut self) -> ImageViewMut<'_> {
        ImageViewMut {
            width: self.width,
            height: self.height,
            format: self.format,
            data: &mut self.data,
        }
    }

    /// A black frame. Like `vec!`, this aborts the process if the memory cannot be had: frames whose
    /// size comes from outside should use [`Image::try_new`].
    pub fn new(width: u32, height: u32, format: PixelFormat) -> Self {
        Image {
            width,
            height,
            format,
            data: vec![0; width as usize * height as usize * format.bytes_per_pixel() as usize],
        }
    }

    /// A black frame, or an error (`"image: cannot allocate N MB for a WxH rgb8 frame"`) if its
    /// buffer cannot be allocated (or its size does not fit in memory at all).
    pub fn try_new(width: u32, height: u32, format: PixelFormat) -> Result<Self> {
        let mut img = Image::new(0, 0, format);
        img.try_reshape(width, height, format)?;
        Ok(img)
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

    /// Reshapes this image in place to `width x height x format`, reusing its allocation; a new
    /// allocation that fails aborts, as with `Vec::resize` (see [`Image::try_reshape`]).
    pub fn reshape(&mut self, width: u32, height: u32, format: PixelFormat) {
        self.width = width;
        self.height = height;
        self.format = format;
        self.data.resize(
            width as usize * height as usize * format.bytes_per_pixel() as usize,
            0,
        );
    }

    /// As [`Image::reshape`], but a buffer that must grow and cannot is an error (`"image: cannot
    /// allocate N MB for a WxH rgb8 frame"`) and leaves the image as it was. Allocation-free when
    /// the capacity suffices, so per-frame reuse stays free of allocations.
    pub fn try_reshape(&mut self, width: u32, height: u32, format: PixelFormat) -> Result<()> {
        try_resize(
            &mut self.data,
            frame_bytes(width, height, format),
            "image",
            || format!("a {width}x{height} {} frame", format.name()),
        )?;
        self.width = width;
        self.height = height;
        self.format = format;
        Ok(())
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
