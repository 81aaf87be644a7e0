//! Reading frames: regular files only (never blocking on a FIFO), the header checked against the
//! pixel budget and the expected size before the frame is allocated, the allocation fallible, and
//! damaged or truncated data refused.
//!
//! Pixels are kept as stored: an EXIF orientation tag (which phones set from how they were held) is
//! not applied. The stored layout is the sensor's, fixed to the camera body and its inclinometer, so
//! one camera file and one calibration serve every shot. OpenCV's `imread` applies the tag, so a
//! camera calibrated there on quarter-turned JPEGs describes frames with the sides swapped; the size
//! check then names the tag ([`check_size`]).

use std::fs::{File, Metadata, OpenOptions};
use std::io::{BufRead, BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::Path;

use image::metadata::Orientation;
use image::{ColorType, ImageDecoder, ImageError, ImageFormat, ImageReader, Limits};

use super::{
    alloc_error, frame_bytes, jpeg, jpeg_entropy, try_resize, Image, PixelFormat, MAX_IMAGE_BYTES,
    MAX_IMAGE_SIDE,
};
use crate::error::{Error, Result};

/// The default pixel budget of [`ReadOptions::max_pixels`], in megapixels (10^6 pixels).
pub const DEFAULT_MAX_MEGAPIXELS: u64 = 100;

/// How [`read_image_with`] and [`decode_image`] check a frame before decoding it. Both checks read
/// only the file's header, so a hostile file (a few kilobytes claiming 65535 x 65535 pixels) is
/// refused before anything frame-sized is allocated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Most pixels (width x height) a frame may have; default [`DEFAULT_MAX_MEGAPIXELS`] x 10^6.
    /// Whatever the budget, sides over [`MAX_IMAGE_SIDE`] and frames over [`MAX_IMAGE_BYTES`] are
    /// refused too.
    pub max_pixels: u64,
    /// The size `(width, height)` frames must have, when the caller knows it (the camera's);
    /// `None` (the default) accepts any size within the budget.
    pub expected_size: Option<(u32, u32)>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_pixels: DEFAULT_MAX_MEGAPIXELS * 1_000_000,
            expected_size: None,
        }
    }
}

impl ReadOptions {
    /// Checks the settings, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        if self.max_pixels == 0 {
            return Err(Error::setting(
                "max_pixels",
                "pixel budget must be > 0, got 0",
            ));
        }
        if let Some((w, h)) = self.expected_size {
            if w == 0 || h == 0 {
                return Err(Error::setting(
                    "expected_size",
                    format!("expected image size must be at least 1x1, got {w}x{h}"),
                ));
            }
        }
        Ok(())
    }
}

/// Decodes an image file (PNG, JPEG, TIFF, PNM; the format is sniffed from the content) with the
/// default [`ReadOptions`]: see [`read_image_with`].
pub fn read_image(path: &Path) -> Result<Image> {
    read_image_with(path, &ReadOptions::default())
}

/// Decodes an image file (PNG, JPEG, TIFF, PNM; the format is sniffed from the content), keeping its
/// pixel type. Refused, with one line naming the file: a path that is not a regular file or a
/// symlink to one (`"frame.png: is not a regular file (a FIFO)"`; a FIFO never blocks the call); a
/// header claiming more pixels than `options.max_pixels` or another size than
/// `options.expected_size`, before the frame is allocated; data that ends early (`"view.jpg: cannot
/// decode: the JPEG data ends early (truncated file?)"`); a frame buffer that cannot be allocated;
/// pixel types other than 8- and 16-bit gray, gray+alpha, RGB and RGBA.
pub fn read_image_with(path: &Path, options: &ReadOptions) -> Result<Image> {
    options.validate()?;
    let io = |e| Error::io(path, e);
    let (mut file, len) = open_regular(path)?;
    // One read serves the format sniffing and, for PNM, the whole header.
    let mut head = Vec::with_capacity(super::pnm::HEADER_BYTES);
    (&mut file)
        .take(super::pnm::HEADER_BYTES as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    let format = sniff(&head, path)?;
    let premultiplied = check_container(&mut file, len, format, path)?;
    if format == ImageFormat::Pnm {
        if let Some(img) = super::pnm::read(&mut file, &head, path, options)? {
            return Ok(img);
        }
        file.rewind().map_err(io)?;
        super::pnm::check_samples_within_maxval(&head, &mut BufReader::new(&mut file), path)?;
    }
    file.rewind().map_err(io)?;
    if format != ImageFormat::Jpeg {
        let mut img = decode(BufReader::new(file), format, None, path, options)?;
        if premultiplied {
            unpremultiply(&mut img);
        }
        return Ok(img);
    }
    // The JPEG decoder reads the whole stream into memory first anyway, and the completeness check
    // walks it.
    let mut bytes = Vec::new();
    bytes
        .try_reserve_exact(usize::try_from(len).unwrap_or(usize::MAX))
        .map_err(|_| {
            alloc_error(
                &path.display().to_string(),
                len.into(),
                "the file's bytes".to_string(),
            )
        })?;
    file.read_to_end(&mut bytes).map_err(io)?;
    decode(Cursor::new(&bytes[..]), format, Some(&bytes), path, options)
}

/// Decodes an image held in memory, as [`read_image_with`] decodes a file; `name` stands for the
/// file in messages.
pub fn decode_image(bytes: &[u8], name: &str, options: &ReadOptions) -> Result<Image> {
    options.validate()?;
    let path = Path::new(name);
    let format = sniff(bytes, path)?;
    let premultiplied = check_container(&mut Cursor::new(bytes), bytes.len() as u64, format, path)?;
    if format == ImageFormat::Pnm {
        if let Some(img) = super::pnm::decode(bytes, path, options)? {
            return Ok(img);
        }
        super::pnm::check_samples_within_maxval(bytes, &mut &bytes[..], path)?;
    }
    let jpeg = (format == ImageFormat::Jpeg).then_some(bytes);
    let mut img = decode(Cursor::new(bytes), format, jpeg, path, options)?;
    if premultiplied {
        unpremultiply(&mut img);
    }
    Ok(img)
}

/// Whether a file starting with `head` is a still image of a kind plumbline reads (PNG, JPEG, TIFF
/// or PNM), whatever its name says: a JPEG named `.mp4` is one image, an MP4 named `.jpg` is not.
pub fn is_still_image(head: &[u8]) -> bool {
    head.starts_with(b"II+\0")
        || head.starts_with(b"MM\0+")
        || matches!(
            image::guess_format(head),
            Ok(ImageFormat::Png | ImageFormat::Jpeg | ImageFormat::Tiff | ImageFormat::Pnm)
        )
}

/// The format of an image starting with `head`; one that plumbline does not read is refused.
fn sniff(head: &[u8], path: &Path) -> Result<ImageFormat> {
    if head.is_empty() {
        return Err(Error::parse(path, "is empty, not an image"));
    }
    // BigTIFF (TIFF with 64-bit offsets), which the TIFF decoder reads but `guess_format` does not
    // know.
    if head.starts_with(b"II+\0") || head.starts_with(b"MM\0+") {
        return Ok(ImageFormat::Tiff);
    }
    match image::guess_format(head) {
        Ok(f @ (ImageFormat::Png | ImageFormat::Jpeg | ImageFormat::Tiff | ImageFormat::Pnm)) => {
            Ok(f)
        }
        Ok(other) => Err(Error::parse(
            path,
            format!(
                "is {} image; plumbline reads PNG, JPEG, TIFF and PNM",
                with_article(
                    &other
                        .extensions_str()
                        .first()
                        .map_or_else(|| format!("{other:?}"), |e| e.to_ascii_uppercase())
                )
            ),
        )),
        Err(_) => Err(Error::parse(
            path,
            "not a recognised image (PNG, JPEG, TIFF or PNM expected)",
        )),
    }
}

/// The checks the decoders skip, on the file's `len` bytes read by `r` (which may be left anywhere):
/// a PNG must run to its IEND chunk ([`png_complete`]), and a TIFF must hold one full-resolution
/// image, since decoders read the first and would drop the others silently, with its samples as
/// they read them ([`check_tiff_samples`]). Returns whether the frame's alpha is premultiplied
/// (a TIFF's associated alpha), which the caller divides out after decoding.
fn check_container<R: Read + Seek>(
    r: &mut R,
    len: u64,
    format: ImageFormat,
    path: &Path,
) -> Result<bool> {
    let io = |e| Error::io(path, e);
    match format {
        ImageFormat::Png => match png_chunks(r, len).map_err(io)? {
            PngChunks::Whole => Ok(false),
            PngChunks::EndsEarly => Err(ends_early(path, format)),
            PngChunks::Animated(frames) => Err(Error::parse(
                path,
                format!(
                    "is an animated PNG of {frames} frames, and plumbline reads one frame a file \
                     (decoders give the first and drop the others): extract the frames first \
                     (e.g. `ffmpeg -i IN.png frame%03d.png`)"
                ),
            )),
        },
        ImageFormat::Tiff => {
            let d = super::tiff::frames(r).map_err(io)?;
            if !d.first_is_full {
                return Err(Error::parse(
                    path,
                    "its first image is a reduced-resolution preview or a mask (NewSubfileType), \
                     which decoders read in place of the full image (stored after it, or in a \
                     SubIFD as DNG stores it): save the full image as a TIFF of its own first",
                ));
            }
            one_frame(d.images, path)?;
            check_tiff_samples(&d, path)
        }
        _ => Ok(false),
    }
}

/// Refuses a palette TIFF (in words of its own, not the decoder's) and a TIFF whose samples the
/// decoders would read wrong without a word: bits in reversed
/// order (`FillOrder` 2, ignored), or samples past the colour ones other than one alpha (an
/// unspecified extra sample, or several, dropped). Returns whether its alpha is associated
/// (premultiplied), which the decoders hand out as it is stored.
fn check_tiff_samples(d: &super::tiff::Directories, path: &Path) -> Result<bool> {
    if d.photometric == Some(super::tiff::PHOTOMETRIC_PALETTE) {
        return Err(Error::parse(
            path,
            "is an indexed-colour (palette) TIFF, which the TIFF decoder does not read: convert it \
             to RGB first (`tiff2rgba IN OUT` from libtiff-tools), or save it as PNG, whose \
             palette plumbline expands",
        ));
    }
    if d.fill_order == 2 {
        return Err(Error::parse(
            path,
            "stores its bits in reversed order (FillOrder 2), which decoders ignore: the pixels \
             would come out scrambled; rewrite it in the usual order first (`tiffcp -f msb2lsb`)",
        ));
    }
    match d.extra_samples.as_slice() {
        [] | [2] => Ok(false),
        [1] => Ok(true),
        [0] => Err(Error::parse(
            path,
            "has an extra sample a pixel of unspecified meaning (ExtraSamples 0), which decoders \
             drop: mark it as alpha (`tiffset -s 338 1 2`) or remove it",
        )),
        more => Err(Error::parse(
            path,
            format!(
                "has {} extra samples a pixel ({} in all; ExtraSamples {more:?}), and plumbline \
                 keeps one alpha at most: the others would be dropped",
                more.len(),
                d.samples_per_pixel
            ),
        )),
    }
}

/// Divides a premultiplied frame's colour by its alpha (rounded; a pixel of alpha 0 stays 0), as
/// libtiff's readers hand associated alpha out unassociated.
fn unpremultiply(img: &mut Image) {
    let channels = img.format.channels() as usize;
    if !matches!(channels, 2 | 4) {
        return;
    }
    if img.format.bytes_per_channel() == 1 {
        for px in img.data.chunks_exact_mut(channels) {
            let a = u32::from(px[channels - 1]);
            for c in &mut px[..channels - 1] {
                *c = match a {
                    0 => 0,
                    _ => ((u32::from(*c) * 255 + a / 2) / a).min(255) as u8,
                };
            }
        }
        return;
    }
    for px in img.data.chunks_exact_mut(channels * 2) {
        let at = (channels - 1) * 2;
        let a = u64::from(u16::from_le_bytes([px[at], px[at + 1]]));
        for c in px[..at].chunks_exact_mut(2) {
            let v = u64::from(u16::from_le_bytes([c[0], c[1]]));
            let out = match a {
                0 => 0,
                _ => ((v * 65535 + a / 2) / a).min(65535) as u16,
            };
            c.copy_from_slice(&out.to_le_bytes());
        }
    }
}

/// A TIFF of `frames` full-resolution images is refused unless it holds one.
fn one_frame(frames: usize, path: &Path) -> Result<()> {
    if frames == 1 {
        return Ok(());
    }
    Err(Error::parse(
        path,
        format!(
            "holds {frames} images (a multi-page TIFF), and plumbline reads one frame a file: split \
             it first (e.g. libtiff's `tiffsplit`)"
        ),
    ))
}

/// What the walk over a PNG's chunks finds.
enum PngChunks {
    /// It runs to its IEND chunk.
    Whole,
    /// It ends before IEND.
    EndsEarly,
    /// Its `acTL` chunk makes it an animation of this many frames (more than one).
    Animated(u32),
}

/// Walks a PNG stream of `len` bytes to its IEND chunk. The decoder stops after the image data, so
/// a file cut in its trailing chunks would pass; and it decodes an animated PNG's first frame
/// only, so an `acTL` chunk of more than one frame is found here. The walk reads the chunks' 8-byte
/// headers (and `acTL`'s frame count).
fn png_chunks<R: Read + Seek>(r: &mut R, len: u64) -> std::io::Result<PngChunks> {
    let mut at = 8u64;
    loop {
        if at + 12 > len {
            return Ok(PngChunks::EndsEarly);
        }
        r.seek(SeekFrom::Start(at))?;
        let mut head = [0u8; 12];
        r.read_exact(&mut head[..8])?;
        let data = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as u64;
        let end = at + 12 + data;
        if end > len {
            return Ok(PngChunks::EndsEarly);
        }
        match &head[4..8] {
            b"IEND" => return Ok(PngChunks::Whole),
            b"acTL" if data >= 4 => {
                r.read_exact(&mut head[8..12])?;
                let frames = u32::from_be_bytes([head[8], head[9], head[10], head[11]]);
                if frames > 1 {
                    return Ok(PngChunks::Animated(frames));
                }
            }
            _ => {}
        }
        at = end;
    }
}

/// Reads the header, checks it, allocates the frame (fallibly) and decodes into it. `jpeg` holds
/// the whole stream of a JPEG, whose completeness is checked before decoding.
fn decode<R: BufRead + Seek>(
    mut reader: R,
    format: ImageFormat,
    jpeg: Option<&[u8]>,
    path: &Path,
    options: &ReadOptions,
) -> Result<Image> {
    #[cfg(feature = "turbojpeg")]
    if let Some(stream) = jpeg {
        if let Some(img) = super::turbo::decode(stream, path, options)? {
            return Ok(img);
        }
    }
    if let Some(why) = jpeg.and_then(jpeg::unsupported_coding) {
        return Err(Error::parse(path, format!("unsupported image: {why}")));
    }
    check_png_header(&mut reader, format, path, options)?;
    let mut reader = ImageReader::with_format(reader, format);
    // The decoders' own allocations (tables, PNG chunks); the frame's size is checked below, with
    // messages of our own.
    let mut limits = Limits::default();
    limits.max_alloc = Some(MAX_IMAGE_BYTES);
    reader.limits(limits);
    let damaged = |d: jpeg::Damage| Error::parse(path, format!("cannot decode: {}", d.message()));
    // A JPEG cut inside its headers fails here: named as cut, not in the decoder's words.
    let mut decoder = reader
        .into_decoder()
        .map_err(|e| match jpeg.map(jpeg::check_complete) {
            Some(Err(d)) => damaged(d),
            _ => decode_error(path, format, &e),
        })?;
    let (w, h) = decoder.dimensions();
    check_size(path, w, h, options, || decoder.orientation().ok())?;
    let color = decoder.color_type();
    let pixel = pixel_format(color).ok_or_else(|| {
        Error::parse(
            path,
            format!(
                "unsupported pixel type {color:?}: plumbline handles 8- and 16-bit gray, gray+alpha, \
                 RGB and RGBA"
            ),
        )
    })?;
    if let Some(stream) = jpeg {
        jpeg::check_complete(stream).map_err(damaged)?;
    }
    let bytes = check_bytes(path, w, h, pixel)?;
    let mut data = Vec::new();
    try_resize(&mut data, bytes, &path.display().to_string(), || {
        format!("its {w}x{h} {} pixels", pixel.name())
    })?;
    // A JPEG's scans are walked on a second thread while the decoder runs (the walk costs about
    // half a decode); damage found there refuses the frame all the same.
    let (decoded, scans) = std::thread::scope(|scope| {
        let walk = jpeg.map(|stream| scope.spawn(move || jpeg_entropy::check_scans(stream)));
        let decoded = decoder.read_image(&mut data);
        let scans = match walk.map(|w| w.join()) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(d))) => Err(damaged(d)),
            Some(Err(_)) => Err(Error::parse(
                path,
                "cannot decode: the JPEG scan check failed",
            )),
        };
        (decoded, scans)
    });
    // Damage found by the walk explains a decoder's error better than the decoder does.
    scans?;
    decoded.map_err(|e| decode_error(path, format, &e))?;
    if cfg!(target_endian = "big") && pixel.bytes_per_channel() == 2 {
        // Decoders give native-endian samples; ours are little-endian.
        for s in data.chunks_exact_mut(2) {
            s.swap(0, 1);
        }
    }
    Image::from_raw(w, h, pixel, data)
}

/// The bytes of a `w` x `h` frame of `pixel` pixels, refused over [`MAX_IMAGE_BYTES`].
pub(super) fn check_bytes(path: &Path, w: u32, h: u32, pixel: PixelFormat) -> Result<u128> {
    let bytes = frame_bytes(w, h, pixel);
    if bytes > MAX_IMAGE_BYTES as u128 {
        return Err(Error::parse(
            path,
            format!(
                "{w}x{h} {} pixels need {} MB, over the {} MB limit",
                pixel.name(),
                bytes.div_ceil(1_000_000),
                MAX_IMAGE_BYTES / 1_000_000
            ),
        ));
    }
    Ok(bytes)
}

/// A PNG whose header claims more than the budget or the largest side, refused from its `IHDR`
/// before the decoder sees it: the PNG decoder refuses a side of 2^31 - 1 itself, as "Memory limit
/// exceeded", before the size could be checked.
fn check_png_header<R: BufRead>(
    reader: &mut R,
    format: ImageFormat,
    path: &Path,
    options: &ReadOptions,
) -> Result<()> {
    if format != ImageFormat::Png {
        return Ok(());
    }
    let Ok(head) = reader.fill_buf() else {
        return Ok(()); // the decoder names a read error itself
    };
    let Some(ihdr) = head.get(12..24).filter(|h| &h[..4] == b"IHDR") else {
        return Ok(());
    };
    let side = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    let (w, h) = (side(&ihdr[4..8]), side(&ihdr[8..12]));
    if u64::from(w) * u64::from(h) > options.max_pixels || w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE
    {
        check_size(path, w, h, options, || None)?;
    }
    Ok(())
}

/// The header's size against the limits and the options. `orientation` reads the file's
/// orientation tag; it is asked only when the size is the expected one with its sides swapped, and a
/// quarter turn is then named in the message.
pub(super) fn check_size(
    path: &Path,
    w: u32,
    h: u32,
    options: &ReadOptions,
    orientation: impl FnOnce() -> Option<Orientation>,
) -> Result<()> {
    if w == 0 || h == 0 {
        return Err(Error::parse(path, "image has zero width or height"));
    }
    let pixels = w as u64 * h as u64;
    if pixels > options.max_pixels {
        return Err(Error::parse(
            path,
            format!(
                "the header claims {w}x{h} pixels ({} MP), over the {} MP budget",
                megapixels(pixels),
                megapixels(options.max_pixels)
            ),
        ));
    }
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(Error::parse(
            path,
            format!("the header claims {w}x{h} pixels, over the limit of {MAX_IMAGE_SIDE} a side"),
        ));
    }
    match options.expected_size {
        Some((ew, eh)) if (ew, eh) != (w, h) => {
            let mut why = format!("is {w}x{h} but the camera file describes {ew}x{eh} images");
            if (h, w) == (ew, eh) {
                if let Some(tag) = orientation().filter(|&o| quarter_turn(o)) {
                    why += &format!(
                        " (its EXIF orientation {} turns it to {ew}x{eh} for display, as OpenCV's \
                         imread reads it, but plumbline levels pixels as stored, the sensor's \
                         layout: calibrate the camera on stored frames, e.g. read with \
                         cv2.IMREAD_IGNORE_ORIENTATION)",
                        tag.to_exif()
                    );
                }
            }
            Err(Error::parse(path, why))
        }
        _ => Ok(()),
    }
}

/// Whether an orientation tag turns the frame a quarter, swapping its sides for display.
fn quarter_turn(o: Orientation) -> bool {
    matches!(
        o,
        Orientation::Rotate90
            | Orientation::Rotate270
            | Orientation::Rotate90FlipH
            | Orientation::Rotate270FlipH
    )
}

/// `n` pixels in megapixels, as short as it stays meaningful: 4295, 12.3, 0.5.
pub(crate) fn megapixels(n: u64) -> String {
    let v = n as f64 / 1e6;
    let text = if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.6}")
    };
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// The pixel types plumbline keeps; `None` for the others.
fn pixel_format(color: ColorType) -> Option<PixelFormat> {
    Some(match color {
        ColorType::L8 => PixelFormat::Gray8,
        ColorType::La8 => PixelFormat::GrayAlpha8,
        ColorType::Rgb8 => PixelFormat::Rgb8,
        ColorType::Rgba8 => PixelFormat::Rgba8,
        ColorType::L16 => PixelFormat::Gray16,
        ColorType::La16 => PixelFormat::GrayAlpha16,
        ColorType::Rgb16 => PixelFormat::Rgb16,
        ColorType::Rgba16 => PixelFormat::Rgba16,
        _ => return None,
    })
}

/// A decoder's error as one line naming the file; data that ends early says so in plain words.
fn decode_error(path: &Path, format: ImageFormat, e: &ImageError) -> Error {
    let text = e.to_string();
    if format == ImageFormat::Tiff && text.contains(NO_LZW_END_CODE) {
        // Not a cut file: the tile or strip is whole and libtiff reads it.
        Error::parse(
            path,
            "cannot decode: an LZW-compressed tile or strip has no end code, which this TIFF \
             decoder needs and libtiff does not (image-rs/image-tiff#395, tiled LZW files); \
             re-save it with Deflate or uncompressed (`tiffcp -c zip IN OUT`)",
        )
    } else if is_eof(e) {
        ends_early(path, format)
    } else if let (ImageFormat::Tiff, ImageError::Unsupported(why)) = (format, e) {
        // The TIFF decoder names a layout it lacks as an unknown colour type (`Unknown(16)` for
        // gray+alpha, `Unknown(24)` for YCbCr or JPEG-in-TIFF, `Unknown(4)` for 4-bit samples).
        Error::parse(
            path,
            format!(
                "unsupported TIFF ({why}): the TIFF decoder reads gray, RGB, RGBA and CMYK of 8 or \
                 16 bits (JPEG-compressed too), not gray+alpha or YCbCr data, nor float samples \
                 or other depths; save it as PNG (which keeps every type plumbline handles)"
            ),
        )
    } else if let ImageError::Unsupported(why) = e {
        // A decoder refusing what it does not read (float TIFF samples, 12-bit JPEG, ...).
        Error::parse(
            path,
            format!(
                "unsupported image ({why}): plumbline handles 8- and 16-bit gray, gray+alpha, RGB \
                 and RGBA"
            ),
        )
    } else {
        Error::parse(
            path,
            format!("cannot decode image: {}", without_debug_structs(&text)),
        )
    }
}

/// `name` with "a" or "an" as it is read aloud: "an AVIF", "a GIF", "an HDR", "an EXR".
fn with_article(name: &str) -> String {
    // Initialisms read letter by letter start with a vowel sound at A, E, F, H, I, L, M, N, O,
    // R, S, X; words read as words (GIF, WEBP, TGA) by their first letter.
    let words = ["GIF", "WEBP", "TGA", "QOI", "PCX"];
    let vowel_sound = match name.chars().next() {
        Some(c) if words.contains(&name) => "AEIOU".contains(c),
        Some(c) => "AEFHILMNORSX".contains(c),
        None => false,
    };
    format!("{} {name}", if vowel_sound { "an" } else { "a" })
}

/// The message the TIFF decoder's LZW reader gives where a stream lacks its end code.
const NO_LZW_END_CODE: &str = "no lzw end code found";

/// A decoder's message with the Rust structures it prints (the PNG decoder's `ChunkType { type:
/// IDAT, critical: true, ... }`) shortened to their first field's value (`IDAT`).
fn without_debug_structs(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(at) = rest.find(" { ") {
        let name_start = rest[..at]
            .rfind(|c: char| !c.is_alphanumeric())
            .map_or(0, |i| i + 1);
        let Some(end) = rest[at..].find(" }").map(|e| at + e + 2) else {
            break;
        };
        let inside = &rest[at + 3..end - 2];
        let first = inside.split(", ").next().unwrap_or("");
        let value = first.split_once(": ").map_or(first, |(_, v)| v);
        out.push_str(&rest[..name_start]);
        out.push_str(value);
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// `"frame.png: cannot decode: the PNG data ends early (truncated file?)"`.
pub(super) fn ends_early(path: &Path, format: ImageFormat) -> Error {
    let name = match format {
        ImageFormat::Png => "PNG",
        ImageFormat::Jpeg => "JPEG",
        ImageFormat::Tiff => "TIFF",
        _ => "PNM",
    };
    Error::parse(
        path,
        format!("cannot decode: the {name} data ends early (truncated file?)"),
    )
}

/// Whether `e`, or an error it wraps, is an unexpected end of file.
fn is_eof(e: &ImageError) -> bool {
    use std::error::Error as _;
    let eof = |io: &std::io::Error| io.kind() == std::io::ErrorKind::UnexpectedEof;
    // `ImageError::source` skips the I/O error it holds and goes to that error's own source.
    if let ImageError::IoError(io) = e {
        if eof(io) {
            return true;
        }
    }
    let mut cause = e.source();
    while let Some(c) = cause {
        if c.downcast_ref::<std::io::Error>().is_some_and(eof) {
            return true;
        }
        cause = c.source();
    }
    false
}

/// `O_NONBLOCK` of `open(2)`, so that a FIFO put in the path's place between the check and the open
/// cannot block it (the `libc` crate is not a dependency; the value differs between platforms:
/// 0o4000 on Linux but for its MIPS, SPARC, Alpha and PA-RISC ports, 4 on the BSDs and Apple's
/// systems). Elsewhere no flag: the check before opening still refuses FIFOs.
#[cfg(unix)]
const O_NONBLOCK: i32 = if cfg!(all(
    any(target_os = "linux", target_os = "android"),
    any(
        target_arch = "x86",
        target_arch = "x86_64",
        target_arch = "arm",
        target_arch = "aarch64",
        target_arch = "riscv32",
        target_arch = "riscv64",
        target_arch = "powerpc",
        target_arch = "powerpc64",
        target_arch = "s390x",
        target_arch = "loongarch64"
    )
)) {
    0o4000
} else if cfg!(any(
    target_os = "macos",
    target_os = "ios",
    target_os = "freebsd",
    target_os = "netbsd",
    target_os = "openbsd",
    target_os = "dragonfly"
)) {
    0x0004
} else {
    0
};

/// Opens `path` for reading if it is a regular file (or a symlink to one), without blocking on a
/// FIFO, and checks the opened file again (the path may have changed in between). Returns the file
/// and its length.
pub(super) fn open_regular(path: &Path) -> Result<(File, u64)> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    require_regular(path, &meta)?;
    let mut options = OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(O_NONBLOCK);
    }
    let file = options.open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    require_regular(path, &meta)?;
    Ok((file, meta.len()))
}

/// `"frame.png: is not a regular file (a FIFO)"` unless `meta` is a regular file's.
fn require_regular(path: &Path, meta: &Metadata) -> Result<()> {
    if meta.is_file() {
        return Ok(());
    }
    let kind = crate::io::file_kind(meta);
    // An I/O error (Python's OSError: IsADirectoryError's family), not a value's.
    let error_kind = if meta.is_dir() {
        std::io::ErrorKind::IsADirectory
    } else {
        std::io::ErrorKind::InvalidInput
    };
    Err(Error::io(
        path,
        std::io::Error::new(error_kind, format!("is not a regular file ({kind})")),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoder_messages_are_made_plain() {
        assert_eq!(
            without_debug_structs(
                "CRC error while decoding ChunkType { type: IDAT, critical: true, private: false } chunk."
            ),
            "CRC error while decoding IDAT chunk."
        );
        assert_eq!(
            without_debug_structs("no struct { here"),
            "no struct { here"
        );
        for (name, said) in [
            ("AVIF", "an AVIF"),
            ("GIF", "a GIF"),
            ("BMP", "a BMP"),
            ("HDR", "an HDR"),
        ] {
            assert_eq!(with_article(name), said);
        }
        // The TIFF decoder's missing LZW end code is no cut file.
        let lzw = ImageError::IoError(std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            NO_LZW_END_CODE,
        ));
        let e = decode_error(Path::new("t.tif"), ImageFormat::Tiff, &lzw).to_string();
        assert!(e.contains("no end code") && !e.contains("truncated"), "{e}");
        let cut = ImageError::IoError(std::io::ErrorKind::UnexpectedEof.into());
        let e = decode_error(Path::new("t.tif"), ImageFormat::Tiff, &cut).to_string();
        assert!(e.contains("ends early"), "{e}");
    }

    #[test]
    fn megapixels_read_well() {
        assert_eq!(megapixels(65535 * 65535), "4295");
        assert_eq!(megapixels(100_000_000), "100");
        assert_eq!(megapixels(12_345_678), "12.3");
        assert_eq!(megapixels(1_000_000), "1");
        assert_eq!(megapixels(500_000), "0.5");
        assert_eq!(megapixels(3072), "0.003072");
    }

    #[test]
    fn options_are_validated_by_field() {
        assert!(ReadOptions::default().validate().is_ok());
        assert_eq!(
            ReadOptions::default().max_pixels,
            DEFAULT_MAX_MEGAPIXELS * 1_000_000
        );
        let zero = ReadOptions {
            max_pixels: 0,
            ..ReadOptions::default()
        };
        assert!(matches!(
            zero.validate(),
            Err(Error::Setting {
                field: "max_pixels",
                ..
            })
        ));
        let empty = ReadOptions {
            expected_size: Some((0, 480)),
            ..ReadOptions::default()
        };
        assert!(matches!(
            empty.validate(),
            Err(Error::Setting {
                field: "expected_size",
                ..
            })
        ));
    }
}
