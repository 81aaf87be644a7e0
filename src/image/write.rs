//! Writing frames: the output's extension picks the format, and a pixel type the format cannot hold
//! is refused (never converted). PNM outputs are the binary `P5` (gray) and `P6` (RGB) that every
//! tool opens, 16-bit samples big-endian as the format says; `P7` (PAM) is written for `.pam` only.

use std::borrow::Cow;
use std::io::{Cursor, Write};
use std::path::Path;

use image::{ExtendedColorType, ImageFormat};

use super::exif_dirs::{entries_of_block, put_directory, write_values, Entry};
use super::metadata::{jpeg_with, Metadata};
use super::{alloc_error, frame_bytes, Image, PixelFormat};
use crate::error::{Error, Result};
use crate::io::{write_atomic_contents, Contents};

/// How PNG files are compressed: the `png` crate's `fdeflate` path, which on a 12 MP RGB8 frame is
/// about 20x faster than its default (zlib-style) level and writes a file no larger (README "Images").
/// PNG is lossless whatever the setting: only time and size change.
pub const PNG_COMPRESSION: png::Compression = png::Compression::Fast;
/// How PNG rows are filtered before compression: per row the filter that compresses best (the `png`
/// crate's default); a single fixed filter (`Sub`, `Up`) saves a third of the time but writes 5%
/// larger files.
pub const PNG_FILTER: png::Filter = png::Filter::Adaptive;

/// The files plumbline writes, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Png,
    Jpeg,
    Tiff,
    /// `.pgm`: `P5`.
    Pgm,
    /// `.ppm`: `P6`.
    Ppm,
    /// `.pnm`: `P5` or `P6`, whichever holds the pixels.
    Pnm,
    /// `.pam`: `P7`.
    Pam,
}

/// The kind of file `path` names, from its extension.
fn kind_for_path(path: &Path) -> Result<Kind> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    Ok(match ext.as_str() {
        "png" => Kind::Png,
        "jpg" | "jpeg" | "jfif" | "jpe" | "jif" => Kind::Jpeg,
        "tif" | "tiff" => Kind::Tiff,
        "pgm" => Kind::Pgm,
        "ppm" => Kind::Ppm,
        "pnm" => Kind::Pnm,
        "pam" => Kind::Pam,
        _ => {
            return Err(Error::invalid(
                path.display().to_string(),
                "output extension must be .png, .jpg, .tif, .pgm, .ppm, .pnm or .pam",
            ))
        }
    })
}

/// The file format for an output path, from its extension (`.pgm`, `.ppm`, `.pnm` and `.pam` are all
/// [`ImageFormat::Pnm`]).
pub fn format_for_path(path: &Path) -> Result<ImageFormat> {
    Ok(match kind_for_path(path)? {
        Kind::Png => ImageFormat::Png,
        Kind::Jpeg => ImageFormat::Jpeg,
        Kind::Tiff => ImageFormat::Tiff,
        Kind::Pgm | Kind::Ppm | Kind::Pnm | Kind::Pam => ImageFormat::Pnm,
    })
}

/// Checks that the file `path` names (by its extension) can hold `pixel` pixels without changing
/// their type, so a caller can refuse before the work rather than at the write. The message names
/// the file, the type and formats that would hold it.
pub fn check_output_type(path: &Path, pixel: PixelFormat) -> Result<()> {
    use PixelFormat::*;
    let kind = kind_for_path(path)?;
    let alpha = matches!(pixel, GrayAlpha8 | GrayAlpha16 | Rgba8 | Rgba16);
    let ok = match kind {
        Kind::Png | Kind::Pam => true,
        Kind::Tiff => !matches!(pixel, GrayAlpha8 | GrayAlpha16),
        Kind::Jpeg => matches!(pixel, Gray8 | Rgb8),
        Kind::Pgm => matches!(pixel, Gray8 | Gray16),
        Kind::Ppm => matches!(pixel, Rgb8 | Rgb16),
        Kind::Pnm => !alpha,
    };
    if ok {
        return Ok(());
    }
    let name = pixel.name();
    // A PNG with a `tRNS` chunk (one colour marked transparent) reads as gray+alpha or RGBA.
    let trns = if alpha {
        " (an alpha channel comes from the input's alpha, or from a PNG's tRNS transparency chunk)"
    } else {
        ""
    };
    let message = match kind {
        Kind::Jpeg => {
            // TIFF holds every type but gray+alpha.
            let formats = match pixel.channels() {
                2 => ".png or .pam",
                _ => ".png or .tif",
            };
            format!(
                "JPEG holds 8-bit gray and RGB only, not {name} pixels; use {formats} \
                 (plumbline keeps pixel types){trns}"
            )
        }
        Kind::Tiff => {
            format!("TIFF output has no gray+alpha, so not {name} pixels; use .png or .pam")
        }
        _ if alpha => format!(
            "PGM, PPM and PNM have no alpha channel, so cannot hold {name} pixels; use .pam or \
             .png{trns}"
        ),
        Kind::Pgm => format!(
            "a .pgm file holds gray pixels, not {name}; use .ppm, .pnm or .png \
             (plumbline keeps pixel types)"
        ),
        _ => format!(
            "a .ppm file holds RGB pixels, not {name}; use .pgm, .pnm or .png \
             (plumbline keeps pixel types)"
        ),
    };
    Err(Error::invalid(path.display().to_string(), message))
}

/// The largest side of a JPEG, pixels (its header holds 16-bit sizes).
pub const MAX_JPEG_SIDE: u32 = 65_535;
/// Room a classic TIFF's 32-bit offsets leave for what is not pixels: the header, the colour
/// profile, the resolution; the strips' offsets and counts (8 bytes a row) are added to it.
const TIFF_OVERHEAD_BYTES: u64 = 16 << 20;

/// Refuses, before any work, a frame of `size` and `pixel` type that `path`'s format cannot hold
/// however it is encoded: a JPEG side over [`MAX_JPEG_SIDE`], a TIFF over its 4 GiB (found only
/// once the frame was warped before, seconds later).
pub fn check_output_fits(path: &Path, pixel: PixelFormat, (w, h): (u32, u32)) -> Result<()> {
    let too = |why: String| Err(Error::invalid(path.display().to_string(), why));
    match kind_for_path(path)? {
        Kind::Jpeg if w.max(h) > MAX_JPEG_SIDE => too(format!(
            "a JPEG is at most {MAX_JPEG_SIDE} pixels a side, and the output is {w}x{h}; use .png \
             or .tif"
        )),
        Kind::Tiff => {
            let bytes = u64::from(w)
                * u64::from(h)
                * u64::from(pixel.channels())
                * u64::from(pixel.bytes_per_channel());
            if bytes + 8 * u64::from(h) + TIFF_OVERHEAD_BYTES > u64::from(u32::MAX) {
                too(format!(
                    "the {w}x{h} output's {bytes} bytes of pixels, with the file's tables, are \
                     over the 4 GiB of a classic TIFF; use .png"
                ))
            } else {
                Ok(())
            }
        }
        _ => Ok(()),
    }
}

/// Encodes to memory in the format named by `path`'s extension, refusing (see
/// [`check_output_type`]) a pixel type the format cannot hold.
pub fn encode_image(img: &Image, path: &Path) -> Result<Vec<u8>> {
    let encoded = encode_file(img, path)?;
    let bytes = encoded.len_hint();
    let mut out = Vec::new();
    out.try_reserve_exact(bytes).map_err(|_| {
        alloc_error(
            &path.display().to_string(),
            bytes as u128,
            "the encoded file".to_string(),
        )
    })?;
    encoded
        .write_into(&mut out)
        .map_err(|e| Error::invalid(path.display().to_string(), format!("cannot encode: {e}")))?;
    Ok(out)
}

/// A frame encoded for its file, written by [`crate::io::write_atomic_contents`] (it is the file's
/// [`Contents`]): runs of bytes written one after the other (an 8-bit PNM file is its header and
/// the frame's own samples, borrowed: no copy of the frame), a 16-bit PNM's header and samples
/// turned big-endian a chunk at a time, or a PNG whose rows are filtered and
/// compressed as they are written, so that no compressed copy of the frame is held (encoding a
/// 12 MP RGB8 PNG to memory first had taken 50 MB beside the frame, a 50 MP RGBA16 one 1 GB).
pub struct Encoded<'a>(Body<'a>);

enum Body<'a> {
    Runs(Vec<Cow<'a, [u8]>>),
    /// A header, then the frame's 16-bit samples turned big-endian (PNM's order) as they are
    /// written, so that no swapped copy of the frame is held.
    BigEndian16 {
        header: Vec<u8>,
        samples: &'a [u8],
    },
    Png(PngStream<'a>),
}

/// Bytes of 16-bit samples swapped at a time on their way out.
const SWAP_CHUNK_BYTES: usize = 256 << 10;

/// Writes little-endian 16-bit `samples` big-endian, a chunk at a time.
fn write_big_endian16(w: &mut dyn Write, samples: &[u8]) -> std::io::Result<()> {
    let mut buf = vec![0u8; SWAP_CHUNK_BYTES.min(samples.len())];
    for chunk in samples.chunks(SWAP_CHUNK_BYTES) {
        let out = &mut buf[..chunk.len()];
        for (o, s) in out.chunks_exact_mut(2).zip(chunk.chunks_exact(2)) {
            o[0] = s[1];
            o[1] = s[0];
        }
        w.write_all(out)?;
    }
    Ok(())
}

/// A PNG still to be written: the frame and the metadata chunks it carries.
struct PngStream<'a> {
    img: &'a Image,
    icc: Option<Vec<u8>>,
    exif: Option<Vec<u8>>,
}

/// Bytes of compressed data per PNG `IDAT` chunk: the stream writer's buffer.
const PNG_IDAT_BYTES: usize = 1 << 20;

impl Encoded<'_> {
    /// The file's size where it is known before writing (runs of bytes), else the frame's (PNG,
    /// compressed as it is written): what [`encode_image`] reserves.
    fn len_hint(&self) -> usize {
        match &self.0 {
            Body::Runs(parts) => parts.iter().map(|p| p.len()).sum(),
            Body::BigEndian16 { header, samples } => header.len() + samples.len(),
            Body::Png(png) => png.img.data.len(),
        }
    }
}

impl Contents for Encoded<'_> {
    fn write_into(&self, w: &mut dyn Write) -> std::io::Result<()> {
        match &self.0 {
            Body::Runs(parts) => parts.iter().try_for_each(|p| w.write_all(p)),
            Body::BigEndian16 { header, samples } => {
                w.write_all(header)?;
                write_big_endian16(w, samples)
            }
            Body::Png(png) => png.write_into(w),
        }
    }
}

impl PngStream<'_> {
    /// The PNG file: signature, header, the ICC profile and EXIF chunks, then the rows through the
    /// `png` crate's stream writer (filtered per row, [`PNG_FILTER`], and compressed by `fdeflate`,
    /// [`PNG_COMPRESSION`], as they go). 16-bit samples are big-endian in PNG and little-endian in a
    /// frame, so they are swapped a chunk at a time.
    fn write_into(&self, w: &mut dyn Write) -> std::io::Result<()> {
        let img = self.img;
        let mut info = png::Info::with_size(img.width, img.height);
        info.icc_profile = self.icc.as_deref().map(Cow::Borrowed);
        info.exif_metadata = self.exif.as_deref().map(Cow::Borrowed);
        let mut encoder = png::Encoder::with_info(w, info)?;
        let (color, depth) = png_color(img.format);
        encoder.set_color(color);
        encoder.set_depth(depth);
        encoder.set_compression(PNG_COMPRESSION);
        encoder.set_filter(PNG_FILTER);
        let mut header = encoder.write_header()?;
        let mut rows = header.stream_writer_with_size(PNG_IDAT_BYTES)?;
        if img.format.bytes_per_channel() == 2 {
            write_big_endian16(&mut rows, &img.data)?;
        } else {
            rows.write_all(&img.data)?;
        }
        rows.finish()?;
        Ok(())
    }
}

/// The `png` crate's colour type and bit depth of a pixel type.
fn png_color(pixel: PixelFormat) -> (png::ColorType, png::BitDepth) {
    let color = match pixel.channels() {
        1 => png::ColorType::Grayscale,
        2 => png::ColorType::GrayscaleAlpha,
        3 => png::ColorType::Rgb,
        _ => png::ColorType::Rgba,
    };
    let depth = if pixel.bytes_per_channel() == 2 {
        png::BitDepth::Sixteen
    } else {
        png::BitDepth::Eight
    };
    (color, depth)
}

/// Encodes a frame for the file `path` in the format its extension names, refusing (see
/// [`check_output_type`]) a pixel type the format cannot hold; write it with
/// [`crate::io::write_atomic_contents`] (beside a sidecar) or [`write_image`].
pub fn encode_file<'a>(img: &'a Image, path: &Path) -> Result<Encoded<'a>> {
    encode_file_with(img, path, &Metadata::default())
}

/// [`encode_file`] carrying `metadata` where the format holds it (module [`super::metadata`]):
/// PNG and JPEG take the ICC profile and the EXIF block (made true of the frame's size), TIFF the
/// profile and the EXIF block's descriptive tags and directories (module `exif_dirs`); PNM
/// neither.
pub fn encode_file_with<'a>(
    img: &'a Image,
    path: &Path,
    metadata: &Metadata,
) -> Result<Encoded<'a>> {
    check_output_type(path, img.format)?;
    if img.width == 0 || img.height == 0 {
        return Err(Error::invalid(
            path.display().to_string(),
            format!(
                "cannot hold a {}x{} image: an image file holds at least 1x1 pixels",
                img.width, img.height
            ),
        ));
    }
    if img.data.len() as u128 != frame_bytes(img.width, img.height, img.format) {
        return Err(Error::invalid(
            "image buffer",
            "size does not match its samples",
        ));
    }
    let kind = kind_for_path(path)?;
    let runs = |parts| Ok(Encoded(Body::Runs(parts)));
    if matches!(kind, Kind::Pgm | Kind::Ppm | Kind::Pnm | Kind::Pam) {
        return Ok(Encoded(pnm(img, kind == Kind::Pam)));
    }
    let exif = metadata.exif_for(img.width, img.height);
    let icc = metadata.icc_for(img.format);
    if kind == Kind::Tiff {
        let carried = TiffCarried {
            icc,
            orientation: metadata.orientation(),
            exif: exif.as_deref().map(entries_of_block).unwrap_or_default(),
        };
        return runs(tiff(img, &carried, path)?);
    }
    if kind == Kind::Png {
        return Ok(Encoded(Body::Png(PngStream {
            img,
            icc: icc.map(<[u8]>::to_vec),
            exif,
        })));
    }
    let with_metadata = |jpeg: Vec<u8>| jpeg_with(jpeg, exif.as_deref(), icc);
    #[cfg(feature = "turbojpeg")]
    if kind == Kind::Jpeg {
        let jpeg = super::turbo::encode(img, path)?;
        return runs(vec![Cow::Owned(with_metadata(jpeg))]);
    }
    // The encoder's working memory (its output) is probed first, where failing to get it is an
    // error: an encoder's own allocations failing aborts the process (`memory allocation of N
    // bytes failed`) under a memory cap.
    let working = img.data.len();
    let mut probe: Vec<u8> = Vec::new();
    if probe.try_reserve_exact(working).is_err() {
        return Err(alloc_error(
            &path.display().to_string(),
            working as u128,
            format!("encoding a {}x{} frame", img.width, img.height),
        ));
    }
    drop(probe);
    // JPEG holds 8-bit samples only (check_output_type), so no byte order is at stake.
    let mut out = Cursor::new(Vec::new());
    image::write_buffer_with_format(
        &mut out,
        &img.data,
        img.width,
        img.height,
        color_type(img.format),
        ImageFormat::Jpeg,
    )
    .map_err(|e| Error::invalid(path.display().to_string(), format!("cannot encode: {e}")))?;
    runs(vec![Cow::Owned(with_metadata(out.into_inner()))])
}

/// Encodes and writes an image atomically (whole or not at all).
pub fn write_image(img: &Image, path: &Path) -> Result<()> {
    write_image_with(img, path, &Metadata::default())
}

/// [`write_image`] carrying `metadata` where the format holds it ([`encode_file_with`]).
pub fn write_image_with(img: &Image, path: &Path, metadata: &Metadata) -> Result<()> {
    let encoded = encode_file_with(img, path, metadata)?;
    write_atomic_contents(&[(path, &encoded)])
}

/// The `image` crate's name for a pixel type.
fn color_type(pixel: PixelFormat) -> ExtendedColorType {
    match pixel {
        PixelFormat::Gray8 => ExtendedColorType::L8,
        PixelFormat::GrayAlpha8 => ExtendedColorType::La8,
        PixelFormat::Rgb8 => ExtendedColorType::Rgb8,
        PixelFormat::Rgba8 => ExtendedColorType::Rgba8,
        PixelFormat::Gray16 => ExtendedColorType::L16,
        PixelFormat::GrayAlpha16 => ExtendedColorType::La16,
        PixelFormat::Rgb16 => ExtendedColorType::Rgb16,
        PixelFormat::Rgba16 => ExtendedColorType::Rgba16,
    }
}

/// Bytes of pixel data a TIFF strip holds at most (whole rows; one row where a row is longer).
const TIFF_STRIP_BYTES: usize = 256 << 10;

/// The resolution a TIFF output declares, pixels per inch: TIFF 6.0's baseline requires
/// `XResolution`, `YResolution` and `ResolutionUnit`, and a frame has no physical size, so the
/// value EXIF and ImageMagick take when none is given (square pixels). An input's own resolution
/// is not carried (a levelled frame's pixels are not the input's).
const TIFF_PIXELS_PER_INCH: u32 = 72;

/// What a TIFF output carries from its input besides the pixels.
struct TiffCarried<'a> {
    /// The ICC profile (tag 34675).
    icc: Option<&'a [u8]>,
    /// The orientation tag, written where it is other than 1.
    orientation: Option<u16>,
    /// The EXIF block's entries for IFD0 (descriptive tags, the Exif and GPS directories).
    exif: Vec<Entry>,
}

/// An uncompressed baseline TIFF (little-endian, classic): the header, the frame's own samples
/// (borrowed: our 16-bit samples are little-endian, as the header says) in strips of whole rows,
/// then the directory. RGBA carries `ExtraSamples` = unassociated alpha, which TIFF 6.0 requires of a
/// fourth sample (libtiff warns without it, and strict readers take it as no alpha); the resolution
/// fields the baseline requires are written ([`TIFF_PIXELS_PER_INCH`]); no tag is written that an
/// uncompressed file does not need, but what `carried` holds.
fn tiff<'a>(img: &'a Image, carried: &TiffCarried, path: &Path) -> Result<Vec<Cow<'a, [u8]>>> {
    use PixelFormat::*;
    const SHORT: u16 = 3;
    const LONG: u16 = 4;
    const RATIONAL: u16 = 5;
    const UNDEFINED: u16 = 7;
    const RESOLUTION_UNIT_INCH: u32 = 2;
    const ICC_PROFILE: u16 = 34675;
    let (w, h) = (img.width as usize, img.height as usize);
    let spp = img.format.channels() as usize;
    let bits = 8 * img.format.bytes_per_channel() as u16;
    let row = w * spp * img.format.bytes_per_channel() as usize;
    let rows_per_strip = (TIFF_STRIP_BYTES / row.max(1)).clamp(1, h);
    let strips = h.div_ceil(rows_per_strip);
    let header_len = 8usize;
    let data_len = img.data.len();
    // After the data: BitsPerSample (when it does not fit its entry), the strips' offsets and
    // byte counts, then the directory; each starts on an even offset.
    let even = |n: usize| n + (n & 1);
    let bits_at = even(header_len + data_len);
    let bits_len = if spp > 2 { 2 * spp } else { 0 };
    let offsets_at = even(bits_at + bits_len);
    let counts_at = offsets_at + 4 * strips;
    // XResolution and YResolution (RATIONAL, eight bytes each, so outside their entries).
    let resolution_at = even(counts_at + 4 * strips);
    let icc_at = resolution_at + 16;
    let icc = carried.icc.unwrap_or_default();
    // The input's EXIF: its values and directories, offsets counted from where they land.
    let exif_at = even(icc_at + icc.len());
    let mut exif = Vec::new();
    let exif_fields = write_values(&carried.exif, exif_at, &mut exif).unwrap_or_default();
    if exif_fields.is_empty() {
        exif.clear();
    }
    let ifd_at = even(exif_at + exif.len());
    let photometric = match img.format {
        Gray8 | Gray16 => 1,
        Rgb8 | Rgb16 | Rgba8 | Rgba16 => 2,
        GrayAlpha8 | GrayAlpha16 => {
            return Err(Error::invalid(
                path.display().to_string(),
                "TIFF output has no gray+alpha; use .png or .pam",
            ))
        }
    };
    let alpha = matches!(img.format, Rgba8 | Rgba16);
    // The orientation tag where it is not the default (top-left).
    let turned = carried.orientation.filter(|&o| o != 1);
    let entries_len = 13
        + usize::from(alpha)
        + usize::from(!icc.is_empty())
        + usize::from(turned.is_some())
        + exif_fields.len();
    let total = ifd_at + 2 + 12 * entries_len + 4;
    let offset = |n: usize| {
        u32::try_from(n).map_err(|_| {
            Error::invalid(
                path.display().to_string(),
                format!("a TIFF of {total} bytes is over the 4 GiB of a classic TIFF; use .png"),
            )
        })
    };
    offset(total)?;
    let mut head = Vec::with_capacity(header_len);
    head.extend_from_slice(b"II");
    head.extend_from_slice(&42u16.to_le_bytes());
    head.extend_from_slice(&offset(ifd_at)?.to_le_bytes());
    let mut tail = vec![0u8; bits_at - (header_len + data_len)];
    tail.extend(
        std::iter::repeat_n(bits, if spp > 2 { spp } else { 0 }).flat_map(u16::to_le_bytes),
    );
    tail.resize(offsets_at - (header_len + data_len), 0);
    for k in 0..strips {
        tail.extend_from_slice(&offset(header_len + k * rows_per_strip * row)?.to_le_bytes());
    }
    for k in 0..strips {
        let rows = rows_per_strip.min(h - k * rows_per_strip);
        tail.extend_from_slice(&offset(rows * row)?.to_le_bytes());
    }
    for _ in 0..2 {
        tail.extend_from_slice(&TIFF_PIXELS_PER_INCH.to_le_bytes());
        tail.extend_from_slice(&1u32.to_le_bytes());
    }
    tail.resize(icc_at - (header_len + data_len), 0);
    tail.extend_from_slice(icc);
    tail.resize(exif_at - (header_len + data_len), 0);
    tail.extend_from_slice(&exif);
    tail.resize(ifd_at - (header_len + data_len), 0);
    // (tag, type, count, value or offset): a value of at most 4 bytes sits in its entry,
    // left-justified.
    let inline_shorts = |a: u16, b: u16| u32::from(a) | u32::from(b) << 16;
    let many = |n: usize, at: usize, one: u32| if n == 1 { Ok(one) } else { offset(at) };
    let mut entries: Vec<(u16, u16, u32, u32)> = vec![
        (256, LONG, 1, img.width),
        (257, LONG, 1, img.height),
        (
            258,
            SHORT,
            spp as u32,
            if spp > 2 {
                offset(bits_at)?
            } else {
                inline_shorts(bits, if spp == 2 { bits } else { 0 })
            },
        ),
        (259, SHORT, 1, 1),
        (262, SHORT, 1, photometric),
        (
            273,
            LONG,
            strips as u32,
            many(strips, offsets_at, header_len as u32)?,
        ),
        (277, SHORT, 1, spp as u32),
        (278, LONG, 1, rows_per_strip as u32),
        (
            279,
            LONG,
            strips as u32,
            many(strips, counts_at, offset(data_len)?)?,
        ),
        (282, RATIONAL, 1, offset(resolution_at)?),
        (283, RATIONAL, 1, offset(resolution_at + 8)?),
        (284, SHORT, 1, 1),
        (296, SHORT, 1, RESOLUTION_UNIT_INCH),
    ];
    if let Some(o) = turned {
        entries.push((274, SHORT, 1, u32::from(o)));
    }
    if alpha {
        entries.push((338, SHORT, 1, 2));
    }
    if !icc.is_empty() {
        // A profile is over 4 bytes (its header alone is 128), so it lies outside its entry.
        entries.push((ICC_PROFILE, UNDEFINED, icc.len() as u32, offset(icc_at)?));
    }
    entries.extend(exif_fields);
    put_directory(&mut tail, entries);
    Ok(vec![
        Cow::Owned(head),
        Cow::Borrowed(&img.data[..]),
        Cow::Owned(tail),
    ])
}

/// A binary PNM file: `P5` (gray) or `P6` (RGB), or `P7` (PAM, any type) when `pam`; maxval 255 or
/// 65535, 16-bit samples most significant byte first.
fn pnm(img: &Image, pam: bool) -> Body<'_> {
    let (w, h, c) = (img.width, img.height, img.format.channels());
    let wide = img.format.bytes_per_channel() == 2;
    let maxval = if wide { 65535 } else { 255 };
    let header = if pam {
        let tupltype = match c {
            1 => "GRAYSCALE",
            2 => "GRAYSCALE_ALPHA",
            3 => "RGB",
            _ => "RGB_ALPHA",
        };
        format!(
            "P7\nWIDTH {w}\nHEIGHT {h}\nDEPTH {c}\nMAXVAL {maxval}\nTUPLTYPE {tupltype}\nENDHDR\n"
        )
    } else {
        format!("P{}\n{w} {h}\n{maxval}\n", if c == 1 { 5 } else { 6 })
    };
    if !wide {
        return Body::Runs(vec![
            Cow::Owned(header.into_bytes()),
            Cow::Borrowed(&img.data),
        ]);
    }
    Body::BigEndian16 {
        header: header.into_bytes(),
        samples: &img.data,
    }
}
