//! What a still output carries over from its input besides the pixels: the ICC colour profile and
//! the EXIF block.
//!
//! Read from the input's own bytes ([`read_metadata`], [`decode_metadata`]): a JPEG's APP2
//! `ICC_PROFILE` chunks, joined in their sequence order, and its first APP1 `Exif` segment holding
//! a TIFF header with the full segments that continue it (exiftool's multi-segment EXIF), up to its
//! first scan; a PNG's `iCCP` chunk (before its image data, the `png`
//! crate's reading) and its first `eXIf` chunk wherever it lies; a TIFF's ICC tag (34675) and its
//! own EXIF directories, as a block (module `exif_dirs`). Written by [`super::write_image_with`]
//! into PNG (`iCCP`, `eXIf`), JPEG (APP1, then APP2, after the JFIF header) and TIFF (the ICC tag,
//! and the block's directories moved into the file's own); PNM and PAM have no place for either.
//!
//! The EXIF block is made true of the output ([`exif_for_frame`]): its pixel dimensions (IFD0's
//! `ImageWidth`/`ImageLength` and the Exif directory's `PixelXDimension`/`PixelYDimension`, where
//! present) become the output's, and its thumbnail (IFD1, a small copy of the unlevelled input) is
//! unlinked and its bytes cut off or blanked; with [`Metadata::upright`] its orientation tag
//! becomes 1 (top-left), since a levelled frame is upright as stored and a viewer turning it by the
//! input's tag would turn it away from upright. An EXIF block with a directory or value outside it
//! is written anew from the entries that read whole; one whose IFD0 does not read is not carried,
//! and neither is an ICC profile without the `acsp` signature of its header or of another colour
//! space than the output's pixels: metadata that cannot be vouched for is left out, never written
//! damaged.

use std::io::{BufRead, BufReader, Cursor, Read, Seek};
use std::path::Path;

use image::ImageDecoder;

use super::PixelFormat;
use crate::error::{Error, Result};

/// The largest metadata block read (an ICC profile or EXIF block, 16 MB): larger ones are not
/// carried.
pub const MAX_METADATA_BYTES: usize = 16 << 20;
/// An ICC profile's header is 128 bytes, with the signature `acsp` at byte 36.
const ICC_HEADER_BYTES: usize = 128;
const ICC_SIGNATURE_AT: usize = 36;
/// Where the header names the profile's colour space (`RGB `, `GRAY`, `CMYK`, ...).
const ICC_SPACE_AT: usize = 16;
/// The prefixes of the JPEG segments holding the EXIF block (APP1) and an ICC chunk (APP2, followed
/// by the chunk's number from 1 and the count).
const JPEG_EXIF: &[u8] = b"Exif\0\0";
const JPEG_ICC: &[u8] = b"ICC_PROFILE\0";
/// A JPEG segment's body is at most 65533 bytes (its length field counts itself).
const JPEG_SEGMENT_BODY: usize = 65533;
/// EXIF tags edited for the output: IFD0's size, its pointer to the Exif directory, the Exif
/// directory's pixel dimensions, and the orientation.
const TAG_IMAGE_WIDTH: u16 = 0x0100;
const TAG_IMAGE_LENGTH: u16 = 0x0101;
const TAG_ORIENTATION: u16 = 0x0112;
const TAG_EXIF_IFD: u16 = 0x8769;
/// The GPS and Interoperability directories' pointers (IFD0's and the Exif directory's).
const TAG_GPS_IFD: u16 = 0x8825;
const TAG_INTEROP_IFD: u16 = 0xa005;
const TAG_PIXEL_X: u16 = 0xa002;
const TAG_PIXEL_Y: u16 = 0xa003;
/// IFD1's JPEG thumbnail: its offset and length (`JPEGInterchangeFormat`, `...Length`).
const TAG_THUMBNAIL_AT: u16 = 0x0201;
const TAG_THUMBNAIL_LEN: u16 = 0x0202;
/// EXIF (TIFF) field types: SHORT, LONG and IFD.
const SHORT: u16 = 3;
const LONG: u16 = 4;
const IFD: u16 = 13;

/// The metadata of a still, carried into its output by [`super::write_image_with`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Metadata {
    /// The ICC colour profile (the profile itself, as an ICC file holds it).
    pub icc_profile: Option<Vec<u8>>,
    /// The EXIF block: a TIFF structure from its byte-order mark (`II` or `MM`), without the
    /// `Exif\0\0` prefix of a JPEG's APP1 segment.
    pub exif: Option<Vec<u8>>,
    /// The output is upright as stored (a levelled frame): the EXIF orientation tag is written as 1
    /// (top-left), whatever the input's said.
    pub upright: bool,
}

impl Metadata {
    /// Whether there is nothing to carry.
    pub fn is_empty(&self) -> bool {
        self.icc_profile.is_none() && self.exif.is_none()
    }

    /// The ICC profile for an output of `pixel` pixels, where it looks like one (its header's
    /// `acsp` signature) of their colour space (`GRAY` for gray and gray+alpha, `RGB ` for RGB and
    /// RGBA): a CMYK file's profile does not describe the RGB pixels the decoder gave.
    pub(super) fn icc_for(&self, pixel: PixelFormat) -> Option<&[u8]> {
        let space: &[u8; 4] = match pixel.channels() {
            1 | 2 => b"GRAY",
            _ => b"RGB ",
        };
        self.icc_profile
            .as_deref()
            .filter(|p| p.len() >= ICC_HEADER_BYTES && p.len() <= MAX_METADATA_BYTES)
            .filter(|p| &p[ICC_SIGNATURE_AT..ICC_SIGNATURE_AT + 4] == b"acsp")
            .filter(|p| &p[ICC_SPACE_AT..ICC_SPACE_AT + 4] == space)
    }

    /// The orientation an output declares (1-8): 1 where upright, else the EXIF block's (a
    /// TIFF input's own tag among them), where it has one.
    pub(super) fn orientation(&self) -> Option<u16> {
        if self.upright {
            return Some(1);
        }
        exif_orientation(self.exif.as_deref()?)
    }

    /// The EXIF block made true of a `width` x `height` output ([`exif_for_frame`]).
    pub(super) fn exif_for(&self, width: u32, height: u32) -> Option<Vec<u8>> {
        let orientation = self.upright.then_some(1);
        exif_for_frame(self.exif.as_deref()?, width, height, orientation)
    }
}

/// Reads the metadata of the image file `path` (PNG, JPEG or TIFF; a PNM holds none). Only opening
/// and reading the file can fail (a path that is not a regular file is refused as
/// [`super::read_image`] refuses it, without blocking on a FIFO); a metadata block that cannot be
/// read is absent.
pub fn read_metadata(path: &Path) -> Result<Metadata> {
    let (file, _) = super::read::open_regular(path)?;
    metadata_from(BufReader::new(file))
        .map_err(|e| Error::io(path, e))?
        .ok_or_else(|| {
            Error::invalid(
                path.display().to_string(),
                "is not an image plumbline reads (JPEG, PNG, TIFF, PNM), so it has no metadata \
                 to carry",
            )
        })
}

/// [`read_metadata`] of an image held in memory (none for bytes of no image format it reads).
pub fn decode_metadata(bytes: &[u8]) -> Metadata {
    metadata_from(Cursor::new(bytes))
        .ok()
        .flatten()
        .unwrap_or_default()
}

/// The metadata of the image `r` reads, by its format; `None` where `r` holds none of the formats
/// plumbline reads (a readings CSV given for an image: carrying nothing from it without a word hid
/// the mistake).
fn metadata_from<R: BufRead + Seek>(mut r: R) -> std::io::Result<Option<Metadata>> {
    let mut head = [0u8; 8];
    let n = read_up_to(&mut r, &mut head)?;
    r.rewind()?;
    let head = &head[..n];
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_METADATA_BYTES as u64 * 4);
    let read = |icc: Option<Vec<u8>>, exif: Option<Vec<u8>>| Metadata {
        icc_profile: icc,
        exif,
        upright: false,
    };
    let pnm = head.len() >= 2 && head[0] == b'P' && (b'1'..=b'7').contains(&head[1]);
    Ok(Some(if head.starts_with(&[0xff, 0xd8]) {
        jpeg_metadata(&mut r)?
    } else if head.starts_with(b"\x89PNG") {
        // `iCCP` precedes the image data, as the format requires, and the decoder inflates it;
        // `eXIf` may follow it (ImageMagick writes it after), so the chunks are walked for it.
        let exif = png_exif(&mut r)?;
        r.rewind()?;
        match image::codecs::png::PngDecoder::with_limits(r, limits) {
            Ok(mut d) => read(d.icc_profile().ok().flatten(), exif),
            Err(_) => read(None, exif),
        }
    } else if head.starts_with(b"II") || head.starts_with(b"MM") {
        // A TIFF holds its EXIF in its own directories (its orientation among them): carried as
        // a block, so a JPEG or PNG output keeps it as EXIF and a TIFF output in its directories.
        let exif = super::exif_dirs::block_of_tiff(&mut r);
        r.rewind()?;
        match image::codecs::tiff::TiffDecoder::new(r) {
            Ok(mut d) => read(d.icc_profile().ok().flatten(), exif),
            Err(_) => read(None, exif),
        }
    } else if pnm {
        Metadata::default()
    } else {
        return Ok(None);
    }))
}

/// A PNG's first `eXIf` chunk, wherever it lies (without the `Exif\0\0` prefix some writers
/// put in front of it); the chunks are passed over by their lengths.
fn png_exif<R: Read + Seek>(r: &mut R) -> std::io::Result<Option<Vec<u8>>> {
    let mut at = 8u64;
    loop {
        r.seek(std::io::SeekFrom::Start(at))?;
        let mut head = [0u8; 8];
        if read_up_to(r, &mut head)? < 8 {
            return Ok(None);
        }
        let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        match &head[4..8] {
            b"IEND" => return Ok(None),
            b"eXIf" if len <= MAX_METADATA_BYTES => {
                let mut body = vec![0u8; len];
                if read_up_to(r, &mut body)? < len {
                    return Ok(None);
                }
                let exif = match body.strip_prefix(JPEG_EXIF) {
                    Some(rest) => rest.to_vec(),
                    None => body,
                };
                return Ok(Some(exif));
            }
            _ => at += 12 + len as u64,
        }
    }
}

/// Reads into `buf` until it is full or the data ends; the number of bytes read.
fn read_up_to(r: &mut (impl Read + ?Sized), buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// A JPEG's EXIF block and ICC profile, from its segments before the first scan. An ICC profile
/// whose chunks do not number 1..=count, each once, is absent.
fn jpeg_metadata(r: &mut impl BufRead) -> std::io::Result<Metadata> {
    let mut soi = [0u8; 2];
    r.read_exact(&mut soi)?;
    let mut exif: Option<Vec<u8>> = None;
    // The last `Exif` segment was full: a block over 64 kB goes on in the next APP1 `Exif`
    // segment (exiftool's multi-segment EXIF), without a TIFF header of its own.
    let mut continues = false;
    let mut chunks: Vec<(u8, u8, Vec<u8>)> = Vec::new();
    while let Some((marker, len)) = next_segment(r)? {
        let wanted = (marker == 0xe1 && (exif.is_none() || continues)) || marker == 0xe2;
        if !wanted {
            std::io::copy(&mut r.by_ref().take(len as u64), &mut std::io::sink())?;
            continue;
        }
        let mut body = vec![0u8; len];
        if read_up_to(r, &mut body)? < len {
            break;
        }
        if marker == 0xe1 {
            // The first `Exif` segment holding a TIFF header (XMP shares APP1), and the segments
            // that continue it.
            let tiff = |e: &&[u8]| e.starts_with(b"II*\0") || e.starts_with(b"MM\0*");
            let data = body.strip_prefix(JPEG_EXIF);
            let full = body.len() == JPEG_SEGMENT_BODY;
            match (exif.as_mut(), data) {
                (None, Some(e)) if tiff(&e) => {
                    exif = Some(e.to_vec());
                    continues = full;
                }
                (Some(block), Some(e))
                    if continues && !tiff(&e) && block.len() + e.len() <= MAX_METADATA_BYTES =>
                {
                    block.extend_from_slice(e);
                    continues = full;
                }
                _ => continues = false,
            }
        } else if let Some(&[seq, count, ref data @ ..]) = body.strip_prefix(JPEG_ICC) {
            chunks.push((seq, count, data.to_vec()));
        }
    }
    chunks.sort_by_key(|c| c.0);
    let count = chunks.first().map_or(0, |c| c.1);
    let whole = !chunks.is_empty()
        && chunks.len() == usize::from(count)
        && chunks
            .iter()
            .enumerate()
            .all(|(i, c)| usize::from(c.0) == i + 1 && c.1 == count);
    let icc_profile = whole.then(|| chunks.into_iter().flat_map(|c| c.2).collect());
    Ok(Metadata {
        icc_profile,
        exif,
        upright: false,
    })
}

/// The next marker segment before the first scan: its marker and body length; `None` at a scan,
/// at the end of the image or of the data, or at a damaged length.
fn next_segment(r: &mut impl BufRead) -> std::io::Result<Option<(u8, usize)>> {
    let mut byte = [0u8; 1];
    let mut next = |r: &mut dyn BufRead| -> std::io::Result<Option<u8>> {
        Ok((read_up_to(r, &mut byte)? == 1).then_some(byte[0]))
    };
    loop {
        // A marker: `FF`, any fill `FF`s, then its code.
        let Some(0xff) = next(r)? else {
            return Ok(None);
        };
        let mut marker = 0xff;
        while marker == 0xff {
            let Some(m) = next(r)? else {
                return Ok(None);
            };
            marker = m;
        }
        match marker {
            0xda | 0xd9 | 0x00 => return Ok(None),
            0x01 | 0xd0..=0xd7 => continue,
            _ => {}
        }
        let mut len = [0u8; 2];
        if read_up_to(r, &mut len)? < 2 {
            return Ok(None);
        }
        let len = usize::from(u16::from_be_bytes(len));
        return Ok((len >= 2).then(|| (marker, len - 2)));
    }
}

/// The EXIF block `exif` made true of a `width` x `height` output: IFD0's `ImageWidth` and
/// `ImageLength` and the Exif directory's `PixelXDimension` and `PixelYDimension`, where present,
/// set to the output's size; IFD0's link to IFD1 (the thumbnail) cut; the orientation tag set to
/// `orientation` where given. A block in which a directory or a value lies outside it (a block
/// cut short, or the first segment of an EXIF block split over several that were not joined) is
/// first written anew from the entries that can be read whole (`exif_dirs::rebuilt_block`:
/// the descriptive tags, the orientation, the Exif and GPS directories), so that nothing written
/// points outside the block; `None` where not even its header and IFD0 can be read.
pub fn exif_for_frame(
    exif: &[u8],
    width: u32,
    height: u32,
    orientation: Option<u16>,
) -> Option<Vec<u8>> {
    let mut e = Exif::of(exif)?;
    if !e.holds_together() {
        e = Exif::of(&super::exif_dirs::rebuilt_block(exif, usize::MAX)?)?;
    }
    let ifd0 = e.u32_at(4)? as usize;
    let mut values = vec![(TAG_IMAGE_WIDTH, width), (TAG_IMAGE_LENGTH, height)];
    if let Some(o) = orientation {
        values.push((TAG_ORIENTATION, u32::from(o)));
    }
    let sub = e.patch_ifd(ifd0, &values)?;
    let n = usize::from(e.u16_at(ifd0)?);
    let link = ifd0 + 2 + 12 * n;
    let thumbnail = match e.u32_at(link)? as usize {
        0 => None,
        ifd1 => e.thumbnail(ifd1),
    };
    e.put_u32(link, 0)?;
    if let Some(sub) = sub {
        e.patch_ifd(sub, &[(TAG_PIXEL_X, width), (TAG_PIXEL_Y, height)])?;
    }
    // The thumbnail's bytes go too: cut off where they end the block (as cameras and exiftool
    // place them), blanked where something follows.
    if let Some((at, len)) = thumbnail {
        if at + len == e.bytes.len() {
            e.bytes.truncate(at);
        } else {
            e.bytes[at..at + len].fill(0);
        }
    }
    Some(e.bytes)
}

/// The orientation (1-8) an EXIF block's IFD0 holds, where it holds one.
pub(super) fn exif_orientation(exif: &[u8]) -> Option<u16> {
    let e = Exif::of(exif)?;
    let entry = e.entry(e.u32_at(4)? as usize, TAG_ORIENTATION)?;
    match e.u16_at(entry + 2)? {
        SHORT => e.u16_at(entry + 8),
        _ => None,
    }
    .filter(|o| (1..=8).contains(o))
}

/// An EXIF block being edited, in its byte order.
struct Exif {
    bytes: Vec<u8>,
    big: bool,
}

impl Exif {
    /// Where the entry of `tag` lies in the directory at `at`, if it has one.
    fn entry(&self, at: usize, tag: u16) -> Option<usize> {
        let n = usize::from(self.u16_at(at)?);
        (0..n)
            .map(|i| at + 2 + 12 * i)
            .find(|&entry| self.u16_at(entry) == Some(tag))
    }

    /// A copy of `exif`, whose byte order its header gives (`None` for another header).
    fn of(exif: &[u8]) -> Option<Self> {
        let big = match exif.get(..4)? {
            b"MM\0*" => true,
            b"II*\0" => false,
            _ => return None,
        };
        Some(Exif {
            bytes: exif.to_vec(),
            big,
        })
    }
}

/// Directories a block's walk from IFD0 visits at most (IFD0, Exif, GPS, Interoperability).
const MAX_WALKED_DIRECTORIES: usize = 4;

impl Exif {
    /// Whether the directories IFD0 reaches (the Exif and GPS ones, and the Exif directory's
    /// Interoperability one) and every value they hold out of line lie inside the block: what a
    /// reader of the output follows. IFD1 (the thumbnail) is not looked at: the output unlinks it.
    fn holds_together(&self) -> bool {
        let mut seen = Vec::new();
        self.u32_at(4)
            .is_some_and(|ifd0| self.directory_holds(ifd0 as usize, &mut seen))
    }

    fn directory_holds(&self, at: usize, seen: &mut Vec<usize>) -> bool {
        if seen.contains(&at) || seen.len() >= MAX_WALKED_DIRECTORIES {
            return false;
        }
        seen.push(at);
        let Some(n) = self.u16_at(at).map(usize::from) else {
            return false;
        };
        // The whole directory and its link to the next.
        if self.u32_at(at + 2 + 12 * n).is_none() {
            return false;
        }
        (0..n).all(|i| {
            let entry = at + 2 + 12 * i;
            let (Some(tag), Some(kind), Some(count), Some(field)) = (
                self.u16_at(entry),
                self.u16_at(entry + 2),
                self.u32_at(entry + 4),
                self.u32_at(entry + 8),
            ) else {
                return false;
            };
            if matches!(tag, TAG_EXIF_IFD | TAG_GPS_IFD | TAG_INTEROP_IFD)
                && count == 1
                && matches!(kind, LONG | IFD)
            {
                return self.directory_holds(field as usize, seen);
            }
            // A type TIFF does not define has no size to check (readers pass over it).
            let len = super::exif_dirs::layout(kind)
                .and_then(|(size, _)| size.checked_mul(count as usize));
            match len {
                Some(len) if len > 4 => (field as usize)
                    .checked_add(len)
                    .is_some_and(|end| end <= self.bytes.len()),
                _ => true,
            }
        })
    }

    /// The `n`-byte (2 or 4) unsigned integer at `at`, in the block's byte order.
    fn uint_at(&self, at: usize, n: usize) -> Option<u32> {
        let b = self.bytes.get(at..at.checked_add(n)?)?;
        let fold = |v: u32, &x: &u8| v << 8 | u32::from(x);
        Some(if self.big {
            b.iter().fold(0, fold)
        } else {
            b.iter().rev().fold(0, fold)
        })
    }

    fn u16_at(&self, at: usize) -> Option<u16> {
        self.uint_at(at, 2).map(|v| v as u16)
    }

    fn u32_at(&self, at: usize) -> Option<u32> {
        self.uint_at(at, 4)
    }

    /// Writes the low `n` bytes (2 or 4) of `v` at `at`, in the block's byte order.
    fn put_uint(&mut self, at: usize, v: u32, n: usize) -> Option<()> {
        let (be, le) = (v.to_be_bytes(), v.to_le_bytes());
        let b = if self.big { &be[4 - n..] } else { &le[..n] };
        self.bytes
            .get_mut(at..at.checked_add(n)?)?
            .copy_from_slice(b);
        Some(())
    }

    fn put_u16(&mut self, at: usize, v: u16) -> Option<()> {
        self.put_uint(at, u32::from(v), 2)
    }

    fn put_u32(&mut self, at: usize, v: u32) -> Option<()> {
        self.put_uint(at, v, 4)
    }

    /// The JPEG thumbnail IFD1 (at `at`) points to: its offset and length, where both lie in the
    /// block.
    fn thumbnail(&self, at: usize) -> Option<(usize, usize)> {
        let value = |tag: u16| {
            self.entry(at, tag)
                .and_then(|entry| self.u32_at(entry + 8))
                .map(|v| v as usize)
        };
        let (start, len) = (value(TAG_THUMBNAIL_AT)?, value(TAG_THUMBNAIL_LEN)?);
        (start.checked_add(len)? <= self.bytes.len() && start >= 8).then_some((start, len))
    }

    /// Sets the single SHORT or LONG entries of the directory at `at` named in `values` (a SHORT
    /// that cannot hold its value becomes a LONG); the Exif directory's offset, where the directory
    /// points to one.
    fn patch_ifd(&mut self, at: usize, values: &[(u16, u32)]) -> Option<Option<usize>> {
        let n = usize::from(self.u16_at(at)?);
        // The whole directory and its link to the next must lie in the block.
        self.u32_at(at + 2 + 12 * n)?;
        let mut sub = None;
        for i in 0..n {
            let entry = at + 2 + 12 * i;
            let (tag, kind, count) = (
                self.u16_at(entry)?,
                self.u16_at(entry + 2)?,
                self.u32_at(entry + 4)?,
            );
            if tag == TAG_EXIF_IFD && matches!(kind, LONG | IFD) && count == 1 {
                sub = Some(self.u32_at(entry + 8)? as usize);
            }
            let Some(&(_, v)) = values.iter().find(|(t, _)| *t == tag) else {
                continue;
            };
            if count != 1 || !matches!(kind, SHORT | LONG) {
                continue;
            }
            match u16::try_from(v) {
                Ok(short) if kind == SHORT => {
                    self.put_u16(entry + 8, short)?;
                    self.put_u16(entry + 10, 0)?;
                }
                _ => {
                    self.put_u16(entry + 2, LONG)?;
                    self.put_u32(entry + 8, v)?;
                }
            }
        }
        Some(sub)
    }
}

/// `jpeg` (a whole JPEG stream from SOI) with the EXIF block and ICC profile put after its JFIF
/// header (after SOI where it has none): APP1 `Exif`, then the APP2 `ICC_PROFILE` chunks. An EXIF
/// block too long for one segment is written anew without its maker note and whatever else does
/// not move, and without its longest values where that is still too long
/// ([`super::exif_dirs::rebuilt_block`]); a
/// profile for more than 255 chunks is left out.
pub(super) fn jpeg_with(jpeg: Vec<u8>, exif: Option<&[u8]>, icc: Option<&[u8]>) -> Vec<u8> {
    let icc_chunk = JPEG_SEGMENT_BODY - JPEG_ICC.len() - 2;
    let fits = |e: &&[u8]| JPEG_EXIF.len() + e.len() <= JPEG_SEGMENT_BODY;
    let rebuilt;
    let exif = match exif {
        Some(e) if !fits(&e) => {
            rebuilt = super::exif_dirs::rebuilt_block(e, JPEG_SEGMENT_BODY - JPEG_EXIF.len());
            rebuilt.as_deref().filter(fits)
        }
        fits_or_none => fits_or_none,
    };
    let icc = icc.filter(|p| p.len().div_ceil(icc_chunk) <= usize::from(u8::MAX));
    if exif.is_none() && icc.is_none() || !jpeg.starts_with(&[0xff, 0xd8]) {
        return jpeg;
    }
    let mut at = 2;
    if jpeg.get(2..4) == Some(&[0xff, 0xe0]) {
        if let Some(&[hi, lo]) = jpeg.get(4..6) {
            at = (4 + usize::from(u16::from_be_bytes([hi, lo]))).min(jpeg.len());
        }
    }
    let mut segments = Vec::new();
    let mut segment = |marker: u8, parts: &[&[u8]]| {
        let len: usize = 2 + parts.iter().map(|p| p.len()).sum::<usize>();
        segments.extend_from_slice(&[0xff, marker]);
        segments.extend_from_slice(&(len as u16).to_be_bytes());
        for p in parts {
            segments.extend_from_slice(p);
        }
    };
    if let Some(e) = exif {
        segment(0xe1, &[JPEG_EXIF, e]);
    }
    if let Some(p) = icc {
        let count = p.len().div_ceil(icc_chunk) as u8;
        for (i, chunk) in p.chunks(icc_chunk).enumerate() {
            segment(0xe2, &[JPEG_ICC, &[i as u8 + 1, count], chunk]);
        }
    }
    let mut out = Vec::with_capacity(jpeg.len() + segments.len());
    out.extend_from_slice(&jpeg[..at]);
    out.extend_from_slice(&segments);
    out.extend_from_slice(&jpeg[at..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little EXIF block in either byte order: IFD0 with ImageWidth (SHORT), Orientation, the Exif
    /// pointer and a link to IFD1; the Exif directory with PixelXDimension (SHORT) and
    /// PixelYDimension (LONG).
    fn block(big: bool) -> Vec<u8> {
        let mut e = Exif {
            bytes: vec![0u8; 8 + 2 + 12 * 3 + 4 + 2 + 12 * 2 + 4 + 2 + 4],
            big,
        };
        e.bytes[..4].copy_from_slice(if big { b"MM\0*" } else { b"II*\0" });
        e.put_u32(4, 8).unwrap();
        let entry = |e: &mut Exif, at: usize, tag: u16, kind: u16, v: u32| {
            e.put_u16(at, tag).unwrap();
            e.put_u16(at + 2, kind).unwrap();
            e.put_u32(at + 4, 1).unwrap();
            if kind == SHORT {
                e.put_u16(at + 8, v as u16).unwrap();
            } else {
                e.put_u32(at + 8, v).unwrap();
            }
        };
        e.put_u16(8, 3).unwrap();
        entry(&mut e, 10, TAG_IMAGE_WIDTH, SHORT, 4032);
        entry(&mut e, 22, TAG_ORIENTATION, SHORT, 6);
        let sub = 8 + 2 + 36 + 4;
        entry(&mut e, 34, TAG_EXIF_IFD, LONG, sub as u32);
        let ifd1 = sub + 2 + 24 + 4;
        e.put_u32(46, ifd1 as u32).unwrap();
        e.put_u16(sub, 2).unwrap();
        entry(&mut e, sub + 2, TAG_PIXEL_X, SHORT, 4032);
        entry(&mut e, sub + 14, TAG_PIXEL_Y, LONG, 3024);
        e.bytes
    }

    #[test]
    fn exif_sizes_orientation_and_thumbnail_are_made_the_outputs() {
        for big in [false, true] {
            let out = exif_for_frame(&block(big), 70000, 3100, Some(1)).expect("edits");
            let e = Exif { bytes: out, big };
            // ImageWidth was a SHORT, too small for 70000: now a LONG.
            assert_eq!((e.u16_at(12), e.u32_at(18)), (Some(LONG), Some(70000)));
            assert_eq!(e.u16_at(30), Some(1), "orientation");
            assert_eq!(e.u32_at(46), Some(0), "the link to the thumbnail");
            let sub = 50;
            assert_eq!(
                (e.u16_at(sub + 4), e.u32_at(sub + 10)),
                (Some(LONG), Some(70000))
            );
            assert_eq!(e.u32_at(sub + 22), Some(3100));
            // Without an orientation, the input's stays.
            let kept = exif_for_frame(&block(big), 10, 10, None).expect("edits");
            assert_eq!(Exif { bytes: kept, big }.u16_at(30), Some(6));
        }
        // A SHORT that holds the new value stays a SHORT.
        let e = Exif {
            bytes: exif_for_frame(&block(false), 640, 480, None).expect("edits"),
            big: false,
        };
        assert_eq!((e.u16_at(12), e.u16_at(18)), (Some(SHORT), Some(640)));
        assert_eq!((e.u16_at(54), e.u16_at(60)), (Some(SHORT), Some(640)));
    }

    #[test]
    fn exif_that_does_not_hold_together_is_rebuilt_or_not_carried() {
        let whole = block(false);
        assert_eq!(exif_for_frame(b"JUNK", 1, 1, None), None);
        // Cut before IFD0 ends: nothing to carry.
        for cut in [3, 9, 30] {
            assert_eq!(
                exif_for_frame(&whole[..cut], 1, 1, None),
                None,
                "cut at {cut}"
            );
        }
        // Cut in IFD0's link or in the Exif directory: written anew from what reads whole (the
        // orientation), pointing nowhere outside.
        for cut in [49, 60] {
            let out = exif_for_frame(&whole[..cut], 1, 1, None).expect("rebuilt");
            assert!(Exif::of(&out).unwrap().holds_together(), "cut at {cut}");
            assert_eq!(exif_orientation(&out), Some(6), "cut at {cut}");
        }
        let mut far = whole.clone();
        far[4..8].copy_from_slice(&9999u32.to_le_bytes());
        assert_eq!(exif_for_frame(&far, 1, 1, None), None);
    }

    fn profile(len: usize) -> Vec<u8> {
        let mut p: Vec<u8> = (0..len).map(|i| (i * 7 % 251) as u8).collect();
        p[ICC_SIGNATURE_AT..ICC_SIGNATURE_AT + 4].copy_from_slice(b"acsp");
        p[ICC_SPACE_AT..ICC_SPACE_AT + 4].copy_from_slice(b"RGB ");
        p
    }

    #[test]
    fn jpeg_segments_written_are_read_back_in_order() {
        // SOI, a JFIF APP0, a table, SOS and EOI: enough of a stream to carry segments.
        let mut jpeg = vec![0xff, 0xd8, 0xff, 0xe0, 0, 4, b'J', b'F'];
        jpeg.extend_from_slice(&[0xff, 0xdb, 0, 3, 9, 0xff, 0xda, 0, 2, 0xff, 0xd9]);
        let icc = profile(150_000);
        let exif = block(true);
        let out = jpeg_with(jpeg.clone(), Some(&exif), Some(&icc));
        // The JFIF header stays first.
        assert_eq!(&out[..8], &jpeg[..8]);
        assert_eq!(&out[8..10], &[0xff, 0xe1]);
        let read = decode_metadata(&out);
        assert_eq!(read.exif.as_deref(), Some(&exif[..]));
        // (Compared without printing 150 kB on a failure.)
        assert!(read.icc_profile.as_deref() == Some(&icc[..]), "the profile");
        // Chunks out of order are joined by number; a missing chunk leaves no profile.
        let mut swapped = jpeg[..8].to_vec();
        let chunk = |seq: u8, data: &[u8]| {
            let mut s = vec![0xff, 0xe2];
            s.extend_from_slice(&((2 + JPEG_ICC.len() + 2 + data.len()) as u16).to_be_bytes());
            s.extend_from_slice(JPEG_ICC);
            s.extend_from_slice(&[seq, 2]);
            s.extend_from_slice(data);
            s
        };
        let small = profile(300);
        swapped.extend(chunk(2, &small[100..]));
        swapped.extend(chunk(1, &small[..100]));
        swapped.extend_from_slice(&jpeg[8..]);
        assert!(decode_metadata(&swapped).icc_profile.as_deref() == Some(&small[..]));
        let mut lost = jpeg[..8].to_vec();
        lost.extend(chunk(2, &small[100..]));
        lost.extend_from_slice(&jpeg[8..]);
        assert_eq!(decode_metadata(&lost).icc_profile, None);
        // Nothing to carry, or not a JPEG: the stream as it was.
        assert_eq!(jpeg_with(jpeg.clone(), None, None), jpeg);
    }

    #[test]
    fn only_profiles_with_their_signature_are_carried() {
        let with = |p: Vec<u8>| Metadata {
            icc_profile: Some(p),
            ..Metadata::default()
        };
        let rgb = PixelFormat::Rgb16;
        assert!(with(profile(200)).icc_for(rgb).is_some());
        assert!(with(profile(200)).icc_for(PixelFormat::Rgba8).is_some());
        assert!(with(vec![0u8; 200]).icc_for(rgb).is_none());
        assert!(with(profile(200)[..100].to_vec()).icc_for(rgb).is_none());
        // Of another colour space than the pixels': an RGB profile on gray, a CMYK file's profile
        // on the RGB its decoder gave.
        assert!(with(profile(200))
            .icc_for(PixelFormat::GrayAlpha8)
            .is_none());
        let mut gray = profile(200);
        gray[ICC_SPACE_AT..ICC_SPACE_AT + 4].copy_from_slice(b"GRAY");
        assert!(with(gray.clone()).icc_for(PixelFormat::Gray8).is_some());
        assert!(with(gray).icc_for(rgb).is_none());
        let mut cmyk = profile(200);
        cmyk[ICC_SPACE_AT..ICC_SPACE_AT + 4].copy_from_slice(b"CMYK");
        assert!(with(cmyk).icc_for(rgb).is_none());
    }

    /// [`block`] with IFD1 (at 80) pointing to a JPEG thumbnail of 50 bytes right after it,
    /// followed by `after` more bytes.
    fn with_thumbnail(after: usize) -> Vec<u8> {
        let mut e = Exif {
            bytes: block(false)[..80].to_vec(),
            big: false,
        };
        e.bytes.resize(110 + 50 + after, 0xab);
        e.put_u16(80, 2).unwrap();
        for (i, (tag, v)) in [(TAG_THUMBNAIL_AT, 110u32), (TAG_THUMBNAIL_LEN, 50)]
            .into_iter()
            .enumerate()
        {
            let at = 82 + 12 * i;
            e.put_u16(at, tag).unwrap();
            e.put_u16(at + 2, LONG).unwrap();
            e.put_u32(at + 4, 1).unwrap();
            e.put_u32(at + 8, v).unwrap();
        }
        e.put_u32(106, 0).unwrap();
        e.bytes
    }

    #[test]
    fn the_thumbnails_bytes_are_cut_off_or_blanked() {
        // At the end of the block (where cameras put it): cut off.
        let out = exif_for_frame(&with_thumbnail(0), 10, 10, None).expect("edits");
        assert_eq!(out.len(), 110);
        // Something after it: blanked in place, the rest as it was.
        let out = exif_for_frame(&with_thumbnail(4), 10, 10, None).expect("edits");
        assert_eq!(out.len(), 164);
        assert!(out[110..160].iter().all(|&b| b == 0));
        assert_eq!(&out[160..], &[0xab; 4]);
        // A thumbnail said to lie beyond the block is left alone (and unlinked).
        let mut far = with_thumbnail(0);
        far[90..94].copy_from_slice(&150u32.to_le_bytes());
        let out = exif_for_frame(&far, 10, 10, None).expect("edits");
        assert_eq!(out.len(), 160);
        assert_eq!(u32::from_le_bytes(out[46..50].try_into().unwrap()), 0);
    }

    #[test]
    fn exif_is_found_after_idat_and_after_an_xmp_or_empty_segment() {
        let exif = block(false);
        // A PNG: signature, IHDR-like chunk, IDAT, then eXIf (with a stray prefix), IEND.
        let chunk = |kind: &[u8], body: &[u8]| {
            let mut c = (body.len() as u32).to_be_bytes().to_vec();
            c.extend_from_slice(kind);
            c.extend_from_slice(body);
            c.extend_from_slice(&[0; 4]);
            c
        };
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        png.extend(chunk(b"IHDR", &[0; 13]));
        png.extend(chunk(b"IDAT", &[1, 2, 3]));
        let mut prefixed = JPEG_EXIF.to_vec();
        prefixed.extend_from_slice(&exif);
        png.extend(chunk(b"eXIf", &prefixed));
        png.extend(chunk(b"IEND", &[]));
        assert_eq!(
            png_exif(&mut Cursor::new(&png)).unwrap(),
            Some(exif.clone())
        );
        // A JPEG whose first APP1 is XMP and second an empty Exif: the third is the block.
        let app1 = |body: &[u8]| {
            let mut s = vec![0xff, 0xe1];
            s.extend_from_slice(&((body.len() + 2) as u16).to_be_bytes());
            s.extend_from_slice(body);
            s
        };
        let mut jpeg = vec![0xff, 0xd8];
        jpeg.extend(app1(b"http://ns.adobe.com/xap/1.0/\0<x/>"));
        jpeg.extend(app1(JPEG_EXIF));
        jpeg.extend(app1(&prefixed));
        jpeg.extend_from_slice(&[0xff, 0xda, 0, 2, 0xff, 0xd9]);
        assert_eq!(decode_metadata(&jpeg).exif, Some(exif));
    }

    /// A little-endian block of 70 kB: IFD0 with Make "ACME" (out of line) and the Exif and GPS
    /// pointers, the Exif directory with ISO 400 (inline) and a 70000-byte UserComment at the end,
    /// the GPS directory with GPSVersionID 2.3.0.0 (inline).
    fn long_block() -> Vec<u8> {
        let mut b = b"II*\0".to_vec();
        b.extend_from_slice(&8u32.to_le_bytes());
        let entry = |b: &mut Vec<u8>, tag: u16, kind: u16, count: u32, field: [u8; 4]| {
            b.extend_from_slice(&tag.to_le_bytes());
            b.extend_from_slice(&kind.to_le_bytes());
            b.extend_from_slice(&count.to_le_bytes());
            b.extend_from_slice(&field);
        };
        // IFD0 at 8 (to 50), Exif at 50 (to 80), GPS at 80 (to 98), "ACME" at 98, the comment at 104.
        b.extend_from_slice(&3u16.to_le_bytes());
        entry(&mut b, 0x010f, 2, 5, 98u32.to_le_bytes());
        entry(&mut b, TAG_EXIF_IFD, LONG, 1, 50u32.to_le_bytes());
        entry(&mut b, TAG_GPS_IFD, LONG, 1, 80u32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&2u16.to_le_bytes());
        entry(&mut b, 0x8827, SHORT, 1, [0x90, 0x01, 0, 0]);
        entry(&mut b, 0x9286, 7, 70_000, 104u32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&1u16.to_le_bytes());
        entry(&mut b, 0x0000, 1, 4, [2, 3, 0, 0]);
        b.extend_from_slice(&0u32.to_le_bytes());
        assert_eq!(b.len(), 98);
        b.extend_from_slice(b"ACME\0\0");
        b.extend(std::iter::repeat_n(b'a', 70_000));
        b
    }

    #[test]
    fn an_exif_block_split_over_segments_is_joined_and_a_cut_one_is_rebuilt() {
        let whole = long_block();
        assert!(Exif::of(&whole).unwrap().holds_together());
        // The tags of the directory at `at`, and of IFD0.
        let dir_tags = |e: &Exif, at: usize| -> Vec<u16> {
            let n = usize::from(e.u16_at(at).expect("directory"));
            (0..n)
                .map(|i| e.u16_at(at + 2 + 12 * i).expect("entry"))
                .collect()
        };
        let tags = |b: &[u8]| {
            let e = Exif::of(b).expect("block");
            dir_tags(&e, e.u32_at(4).expect("IFD0") as usize)
        };
        // exiftool's multi-segment EXIF: full APP1 `Exif` segments, the later ones without a
        // TIFF header of their own.
        let first = JPEG_SEGMENT_BODY - JPEG_EXIF.len();
        let app1 = |data: &[u8]| {
            let mut s = vec![0xff, 0xe1];
            s.extend_from_slice(&((JPEG_EXIF.len() + data.len() + 2) as u16).to_be_bytes());
            s.extend_from_slice(JPEG_EXIF);
            s.extend_from_slice(data);
            s
        };
        let jpeg = |segments: &[&[u8]]| {
            let mut j = vec![0xff, 0xd8];
            for s in segments {
                j.extend(app1(s));
            }
            j.extend_from_slice(&[0xff, 0xda, 0, 2, 0xff, 0xd9]);
            j
        };
        let split = jpeg(&[&whole[..first], &whole[first..]]);
        assert_eq!(decode_metadata(&split).exif.as_deref(), Some(&whole[..]));
        let carried = exif_for_frame(&whole, 640, 480, None).expect("carried");
        assert_eq!(carried.len(), whole.len(), "carried whole into PNG or TIFF");
        // A second `Exif` segment after one that is not full starts nothing.
        let short = jpeg(&[&whole[..1000], &whole[first..]]);
        assert_eq!(
            decode_metadata(&short).exif.as_deref(),
            Some(&whole[..1000])
        );
        // Only the first segment (the rest lost, or a reader that does not join them): the
        // UserComment runs past the block, so the block is written anew without it, with the make
        // and the GPS directory, and nothing in it points outside.
        let cut = decode_metadata(&jpeg(&[&whole[..first]]))
            .exif
            .expect("first segment");
        assert_eq!(cut.len(), first);
        assert!(!Exif::of(&cut).unwrap().holds_together());
        let rebuilt = exif_for_frame(&cut, 640, 480, None).expect("rebuilt");
        assert!(Exif::of(&rebuilt).unwrap().holds_together());
        // (with the resolution tags a rebuilt block always has: exif_dirs)
        let ifd0 = tags(&rebuilt);
        assert!(
            [0x010f, TAG_EXIF_IFD, TAG_GPS_IFD]
                .iter()
                .all(|t| ifd0.contains(t)),
            "{ifd0:x?}"
        );
        let e = Exif::of(&rebuilt).expect("block");
        let sub = e
            .entry(e.u32_at(4).expect("IFD0") as usize, TAG_EXIF_IFD)
            .and_then(|at| e.u32_at(at + 8))
            .expect("Exif directory");
        let exif_tags = dir_tags(&e, sub as usize);
        assert!(
            exif_tags.contains(&0x8827) && !exif_tags.contains(&0x9286),
            "ISO kept, the comment left out: {exif_tags:x?}"
        );
        assert!(rebuilt.len() < 1000, "{} bytes", rebuilt.len());
    }
}
