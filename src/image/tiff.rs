//! The check TIFF decoders skip: that the file holds one frame. A TIFF is a chain of image file
//! directories (IFDs), one per image; decoders read the first and ignore the rest, so a stack of
//! frames (a burst, a multi-page scan) would pass as its first frame with the others silently
//! dropped. [`frames`] walks the chain (classic TIFF and BigTIFF, either byte order) and counts the
//! full-resolution images, leaving out those `NewSubfileType` marks as reduced-resolution previews or
//! transparency masks.

use std::io::{self, Read, Seek, SeekFrom};

/// Most directories walked: a file with more (or whose chain loops) is counted as this many.
const MAX_DIRECTORIES: usize = 4096;

/// The `NewSubfileType` tag and its bits for a reduced-resolution image and a transparency mask.
const NEW_SUBFILE_TYPE: u16 = 254;
const REDUCED_RESOLUTION: u64 = 1;
const TRANSPARENCY_MASK: u64 = 4;

/// The TIFF field types a `NewSubfileType` value may come as (LONG otherwise).
const SHORT: u16 = 3;
const LONG8: u16 = 16;

/// Tags of the first directory read for what the decoders get wrong silently: the bit order in a
/// byte, the samples a pixel, and what the samples past the colour ones are.
const FILL_ORDER: u16 = 266;
const SAMPLES_PER_PIXEL: u16 = 277;
const EXTRA_SAMPLES: u16 = 338;
/// `PhotometricInterpretation`, and its value for indexed colour (a palette), which the decoder
/// refuses in words of its own.
const PHOTOMETRIC: u16 = 262;
pub(super) const PHOTOMETRIC_PALETTE: u64 = 3;

/// Most `ExtraSamples` values read.
const MAX_EXTRA_SAMPLES: u64 = 16;

/// How the header says numbers are laid out.
#[derive(Clone, Copy)]
struct Layout {
    little: bool,
    big_tiff: bool,
}

impl Layout {
    /// The unsigned number in the bytes `b` (at most 8), in the file's byte order.
    fn uint(self, b: &[u8]) -> u64 {
        let digit = |n: u64, &byte: &u8| n << 8 | u64::from(byte);
        if self.little {
            b.iter().rev().fold(0, digit)
        } else {
            b.iter().fold(0, digit)
        }
    }

    fn u16(self, b: &[u8]) -> u16 {
        self.uint(&b[..2]) as u16
    }

    /// An offset or a count of the file's width (4 bytes, 8 in BigTIFF).
    fn word(self, b: &[u8]) -> u64 {
        self.uint(&b[..if self.big_tiff { 8 } else { 4 }])
    }
}

/// What the chain of directories holds.
pub(super) struct Directories {
    /// Full-resolution images (at least 1).
    pub(super) images: usize,
    /// Whether the first directory, the one decoders read, is one of them (not a preview or a
    /// mask, which DNG-like files put first with the full image after it or in a SubIFD).
    pub(super) first_is_full: bool,
    /// The first directory's `FillOrder` (1, the default: bits from the highest; 2 reversed).
    pub(super) fill_order: u64,
    /// Its `SamplesPerPixel` (1 by default).
    pub(super) samples_per_pixel: u64,
    /// Its `ExtraSamples` values: 0 unspecified, 1 associated (premultiplied) alpha, 2 unassociated.
    pub(super) extra_samples: Vec<u64>,
    /// Its `PhotometricInterpretation`, where it has one.
    pub(super) photometric: Option<u64>,
}

/// The directories of the TIFF read by `r` (positioned anywhere). A directory that cannot be read
/// ends the walk: the decoder reports damage in the first one itself.
pub(super) fn frames<R: Read + Seek>(r: &mut R) -> io::Result<Directories> {
    let whole = |images: usize, first_is_full: bool| Directories {
        images: images.max(1),
        first_is_full,
        fill_order: 1,
        samples_per_pixel: 1,
        extra_samples: Vec::new(),
        photometric: None,
    };
    r.seek(SeekFrom::Start(0))?;
    let mut head = [0u8; 16];
    let n = read_up_to(r, &mut head)?;
    let little = match &head[..2] {
        b"II" => true,
        b"MM" => false,
        _ => return Ok(whole(1, true)),
    };
    let probe = Layout {
        little,
        big_tiff: false,
    };
    let layout = match probe.u16(&head[2..4]) {
        42 => probe,
        43 => Layout {
            little,
            big_tiff: true,
        },
        _ => return Ok(whole(1, true)),
    };
    // The first directory's offset follows the version (and, in BigTIFF, the offsets' size and
    // padding): a word at byte 4, or 8.
    let at = if layout.big_tiff { 8 } else { 4 };
    let mut next = layout.word(&head[at..]);
    if n < 2 * at {
        return Ok(whole(1, true));
    }
    let (count_bytes, entry_bytes) = if layout.big_tiff { (8, 20) } else { (2, 12) };
    let mut seen = Vec::new();
    let mut images = 0;
    let mut first_is_full = true;
    let mut first = whole(1, true);
    while next != 0 && seen.len() < MAX_DIRECTORIES && !seen.contains(&next) {
        seen.push(next);
        r.seek(SeekFrom::Start(next))?;
        let mut count = [0u8; 8];
        if read_up_to(r, &mut count[..count_bytes])? < count_bytes {
            break;
        }
        let entries = layout.uint(&count[..count_bytes]);
        let Some(len) = entries
            .checked_mul(entry_bytes as u64)
            .and_then(|l| usize::try_from(l).ok())
            .filter(|&l| l <= entry_bytes * usize::from(u16::MAX))
        else {
            break;
        };
        let mut table = vec![0u8; len + 8];
        let want = len + if layout.big_tiff { 8 } else { 4 };
        if read_up_to(r, &mut table[..want])? < want {
            break;
        }
        let mut kind = 0u64;
        if seen.len() == 1 {
            read_first_tags(r, layout, &table[..len], entry_bytes, &mut first)?;
        }
        for e in table[..len].chunks_exact(entry_bytes) {
            if layout.u16(&e[0..2]) == NEW_SUBFILE_TYPE {
                // One value, held in the entry itself: a LONG as the specification says (LONG8 in
                // BigTIFF), or a SHORT as some writers put it.
                let value = if layout.big_tiff {
                    &e[12..20]
                } else {
                    &e[8..12]
                };
                let bytes = value_bytes(layout.u16(&e[2..4]));
                // (A LONG8 in a classic TIFF's 4-byte field reads only those 4 bytes.)
                kind = layout.uint(&value[..bytes.min(value.len())]);
            }
        }
        let full = kind & (REDUCED_RESOLUTION | TRANSPARENCY_MASK) == 0;
        if seen.len() == 1 {
            first_is_full = full;
        }
        if full {
            images += 1;
        }
        next = layout.word(&table[len..]);
    }
    Ok(Directories {
        images: images.max(1),
        first_is_full,
        ..first
    })
}

/// The first directory's `FillOrder`, `SamplesPerPixel`, `ExtraSamples` and
/// `PhotometricInterpretation` into `d`, from its
/// entries `table` (values held in an entry, or at the offset it gives: `r` seeks there).
fn read_first_tags<R: Read + Seek>(
    r: &mut R,
    layout: Layout,
    table: &[u8],
    entry_bytes: usize,
    d: &mut Directories,
) -> io::Result<()> {
    let value_at = if layout.big_tiff { 12 } else { 8 };
    for e in table.chunks_exact(entry_bytes) {
        let tag = layout.u16(&e[0..2]);
        if !matches!(
            tag,
            FILL_ORDER | SAMPLES_PER_PIXEL | EXTRA_SAMPLES | PHOTOMETRIC
        ) {
            continue;
        }
        let size = value_bytes(layout.u16(&e[2..4]));
        let count = layout.uint(&e[4..value_at]).min(MAX_EXTRA_SAMPLES);
        let field = &e[value_at..];
        let bytes = count as usize * size;
        let values = if bytes <= field.len() {
            field[..bytes].to_vec()
        } else {
            let mut held = vec![0u8; bytes];
            r.seek(SeekFrom::Start(layout.word(field)))?;
            if read_up_to(r, &mut held)? < bytes {
                continue; // the decoder names a damaged directory
            }
            held
        };
        let mut values = values.chunks_exact(size).map(|v| layout.uint(v));
        match tag {
            FILL_ORDER => d.fill_order = values.next().unwrap_or(1),
            SAMPLES_PER_PIXEL => d.samples_per_pixel = values.next().unwrap_or(1),
            PHOTOMETRIC => d.photometric = values.next(),
            _ => d.extra_samples = values.collect(),
        }
    }
    Ok(())
}

/// Bytes of one value of the unsigned integer field type `kind` these tags come as: SHORT, LONG8,
/// and LONG for any other.
fn value_bytes(kind: u16) -> usize {
    match kind {
        SHORT => 2,
        LONG8 => 8,
        _ => 4,
    }
}

/// Reads into `buf` until it is full or the data ends; the bytes read.
fn read_up_to<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}
