//! EXIF directories moved between an EXIF block and a TIFF file.
//!
//! A JPEG or PNG holds EXIF as a block: a TIFF structure of its own, whose IFD0 points to the Exif
//! and GPS directories, every offset counted from the block's start. A TIFF holds the same
//! directories in the file itself, IFD0 being the image's own directory and the offsets counted
//! from the file's start. Moving one to the other moves every offset, so the directories are read
//! entry by entry into [`Entry`]s (values in little-endian order, whatever the source's) and written
//! anew where they land ([`write_values`], [`block_of`]).
//!
//! What moves: IFD0's tags that describe the picture ([`DESCRIPTIVE`]: make, model, date, ...),
//! its orientation into a block (a TIFF writer writes its own), and the Exif, GPS and
//! Interoperability directories whole, but for the maker note (`MakerNote`, a vendor's structure
//! whose own offsets count from the block's start: moved, they would point astray, so it is left
//! out rather than written damaged) and any entry of a type TIFF 6.0 does not define. IFD0's
//! layout tags (size, strips, compression, resolution) belong to the pixels they describe, and the
//! thumbnail's IFD1 to the unlevelled input: neither moves. Into a TIFF, neither do the tags EXIF
//! allows in compressed files only nor the Interoperability directory ([`COMPRESSED_ONLY`]); a
//! directory written anew gains the tags EXIF requires ([`REQUIRED_IN_BLOCK`],
//! [`REQUIRED_IN_EXIF`]). Each directory is read once, and only from its place (a loop of pointers
//! or one directory pointed to twice is left out). BigTIFF's directories are not read.

use std::io::{Read, Seek, SeekFrom};

/// The directories pointed to: Exif (from IFD0), GPS (from IFD0), Interoperability (from Exif).
const TAG_EXIF_IFD: u16 = 0x8769;
const TAG_GPS_IFD: u16 = 0x8825;
const TAG_INTEROP_IFD: u16 = 0xa005;
/// The vendor's maker note in the Exif directory (left out: its offsets do not move with it).
const TAG_MAKER_NOTE: u16 = 0x927c;
const TAG_ORIENTATION: u16 = 0x0112;
/// IFD0's tags that describe the picture rather than its pixels' layout: ImageDescription, Make,
/// Model, Software, DateTime, Artist, HostComputer, Copyright.
pub(super) const DESCRIPTIVE: [u16; 8] = [
    0x010e, 0x010f, 0x0110, 0x0131, 0x0132, 0x013b, 0x013c, 0x8298,
];
/// The Exif directory's tags that EXIF 2.3 allows in compressed files only (JPEG), left out of a
/// TIFF output's: ComponentsConfiguration, CompressedBitsPerPixel, PixelXDimension,
/// PixelYDimension, and the Interoperability directory (DCF's).
const COMPRESSED_ONLY: [u16; 5] = [0x9101, 0x9102, 0xa002, 0xa003, TAG_INTEROP_IFD];
/// IFD0's tags EXIF requires of a JPEG's block, added to a block written anew where its source
/// has none: XResolution and YResolution (RATIONAL), ResolutionUnit and YCbCrPositioning
/// (SHORT), with the values EXIF takes for a picture of no physical size (72 per inch, centred).
const REQUIRED_IN_BLOCK: [(u16, u16, [u8; 8]); 4] = [
    (0x011a, 5, [72, 0, 0, 0, 1, 0, 0, 0]),
    (0x011b, 5, [72, 0, 0, 0, 1, 0, 0, 0]),
    (0x0128, 3, [2, 0, 0, 0, 0, 0, 0, 0]),
    (0x0213, 3, [1, 0, 0, 0, 0, 0, 0, 0]),
];
/// The Exif directory's tags EXIF requires, added where a directory is written anew without them:
/// ExifVersion (2.3) and FlashpixVersion (1.0), UNDEFINED, in every file; in a JPEG's block
/// (not a TIFF's: [`COMPRESSED_ONLY`]) also ComponentsConfiguration (Y Cb Cr) and
/// PixelXDimension and PixelYDimension (LONG; the output's size is set by
/// [`super::metadata::exif_for_frame`]).
const REQUIRED_IN_EXIF: [(u16, u16, u32, [u8; 4]); 5] = [
    (0x9000, 7, 4, *b"0230"),
    (0xa000, 7, 4, *b"0100"),
    (0x9101, 7, 4, [1, 2, 3, 0]),
    (0xa002, LONG, 1, [0; 4]),
    (0xa003, LONG, 1, [0; 4]),
];

/// Adds to `entries` the entry (tag, type, count, value) where it has none of that tag.
fn add_missing(entries: &mut Vec<Entry>, (tag, kind, count, value): (u16, u16, u32, &[u8])) {
    if entries.iter().all(|e| e.tag != tag) {
        entries.push(Entry {
            tag,
            kind,
            count,
            value: Value::Data(value.to_vec()),
        });
    }
}
/// IFD0, as the directory a pointer is found in (no tag points to it).
const TAG_IFD0: u16 = 0;
/// The most bytes read from a source in all (the largest metadata block carried).
const READ_BUDGET: usize = super::metadata::MAX_METADATA_BYTES;
/// TIFF field types: LONG and IFD (a directory's offset).
const LONG: u16 = 4;
const IFD: u16 = 13;

/// One directory entry: its tag, field type and count, and its value.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Entry {
    tag: u16,
    kind: u16,
    count: u32,
    value: Value,
}

#[derive(Debug, Clone, PartialEq)]
enum Value {
    /// The value's bytes, little-endian.
    Data(Vec<u8>),
    /// The directory a pointer entry points to.
    Dir(Vec<Entry>),
}

/// Bytes per value of a TIFF 6.0 field type and the size of the numbers a byte order turns (a
/// RATIONAL is two LONGs); `None` for a type it does not define.
pub(super) fn layout(kind: u16) -> Option<(usize, usize)> {
    match kind {
        1 | 2 | 6 | 7 => Some((1, 1)),
        3 | 8 => Some((2, 2)),
        4 | 9 | 11 | IFD => Some((4, 4)),
        5 | 10 => Some((8, 4)),
        12 => Some((8, 8)),
        _ => None,
    }
}

/// Bytes at offsets: an EXIF block in memory, or a TIFF file.
pub(super) trait Source {
    /// Fills `buf` from offset `at`; `None` where the source ends first.
    fn read_at(&mut self, at: u64, buf: &mut [u8]) -> Option<()>;
}

impl Source for &[u8] {
    fn read_at(&mut self, at: u64, buf: &mut [u8]) -> Option<()> {
        let at = usize::try_from(at).ok()?;
        buf.copy_from_slice(self.get(at..at.checked_add(buf.len())?)?);
        Some(())
    }
}

/// A file read by seeking.
pub(super) struct Seeker<R>(pub R);

impl<R: Read + Seek> Source for Seeker<R> {
    fn read_at(&mut self, at: u64, buf: &mut [u8]) -> Option<()> {
        self.0.seek(SeekFrom::Start(at)).ok()?;
        self.0.read_exact(buf).ok()
    }
}

/// Reads directories from a TIFF structure in its byte order, within [`READ_BUDGET`].
struct Reader<S> {
    src: S,
    big: bool,
    budget: usize,
    /// The directories read so far: one pointed to again (a loop, or the GPS pointer giving the
    /// Exif directory's place) is not read twice.
    visited: Vec<u64>,
}

impl<S: Source> Reader<S> {
    /// The structure's header: its byte order (`II` or `MM`, classic TIFF's 42) and IFD0's offset.
    fn open(mut src: S) -> Option<(Self, u64)> {
        let mut head = [0u8; 8];
        src.read_at(0, &mut head)?;
        let big = match &head[..4] {
            b"MM\0*" => true,
            b"II*\0" => false,
            _ => return None,
        };
        let r = Reader {
            src,
            big,
            budget: READ_BUDGET,
            visited: Vec::new(),
        };
        let ifd0 = r.number(&head[4..8]);
        Some((r, ifd0))
    }

    /// The unsigned number `b` holds in the source's byte order.
    fn number(&self, b: &[u8]) -> u64 {
        let fold = |v: u64, &x: &u8| v << 8 | u64::from(x);
        if self.big {
            b.iter().fold(0, fold)
        } else {
            b.iter().rev().fold(0, fold)
        }
    }

    /// `len` bytes from `at`, counted against the budget.
    fn bytes(&mut self, at: u64, len: usize) -> Option<Vec<u8>> {
        self.budget = self.budget.checked_sub(len)?;
        let mut buf = vec![0u8; len];
        self.src.read_at(at, &mut buf)?;
        Some(buf)
    }

    /// The entries of the directory at `at` (reached through the pointer `from`, [`TAG_IFD0`] for
    /// IFD0) whose tags `keep` names, the pointers of its place followed (their directories'
    /// entries all kept, but the maker note), each directory read once. An entry that cannot be
    /// read whole (its value outside the source, a type TIFF does not define, a pointer out of
    /// place or to a directory read already) is left out; `None` where the directory itself
    /// cannot be read.
    fn dir(&mut self, at: u64, from: u16, keep: &dyn Fn(u16) -> bool) -> Option<Vec<Entry>> {
        if self.visited.contains(&at) {
            return None;
        }
        self.visited.push(at);
        let n = self.bytes(at, 2)?;
        let n = self.number(&n) as usize;
        let raw = self.bytes(at + 2, 12 * n)?;
        let mut entries = Vec::new();
        for e in raw.chunks_exact(12) {
            let (tag, kind) = (self.number(&e[..2]) as u16, self.number(&e[2..4]) as u16);
            let count = self.number(&e[4..8]) as u32;
            let field = &e[8..12];
            if !keep(tag) || tag == TAG_MAKER_NOTE {
                continue;
            }
            if matches!(tag, TAG_EXIF_IFD | TAG_GPS_IFD | TAG_INTEROP_IFD) {
                // IFD0 points to the Exif and GPS directories, the Exif directory to the
                // Interoperability one; a pointer elsewhere is not followed.
                let placed = match from {
                    TAG_IFD0 => matches!(tag, TAG_EXIF_IFD | TAG_GPS_IFD),
                    TAG_EXIF_IFD => tag == TAG_INTEROP_IFD,
                    _ => false,
                };
                let follow = placed && count == 1 && matches!(kind, LONG | IFD);
                let sub_at = self.number(field);
                let sub = match follow {
                    true => self.dir(sub_at, tag, &|_| true),
                    false => None,
                };
                if let Some(sub) = sub.filter(|d| !d.is_empty()) {
                    entries.push(Entry {
                        tag,
                        kind: LONG,
                        count: 1,
                        value: Value::Dir(sub),
                    });
                }
                continue;
            }
            let Some((size, unit)) = layout(kind) else {
                continue;
            };
            let Some(len) = size.checked_mul(count as usize) else {
                continue;
            };
            let value_at = self.number(field);
            let data = match len {
                0..=4 => Some(field[..len].to_vec()),
                _ => self.bytes(value_at, len),
            };
            let Some(mut data) = data else {
                continue;
            };
            if self.big {
                data.chunks_exact_mut(unit).for_each(<[u8]>::reverse);
            }
            entries.push(Entry {
                tag,
                kind,
                count,
                value: Value::Data(data),
            });
        }
        Some(entries)
    }
}

/// Whether IFD0's `tag` moves: a descriptive tag or a pointer to the Exif or GPS directory, and
/// the orientation where `orientation`.
fn moves(tag: u16, orientation: bool) -> bool {
    DESCRIPTIVE.contains(&tag)
        || matches!(tag, TAG_EXIF_IFD | TAG_GPS_IFD)
        || orientation && tag == TAG_ORIENTATION
}

/// IFD0's entries of the TIFF structure `src` that move, with their directories; `None` where its
/// header or IFD0 cannot be read, or nothing moves.
fn read_ifd0<S: Source>(src: S, orientation: bool) -> Option<Vec<Entry>> {
    let (mut r, ifd0) = Reader::open(src)?;
    let entries = r.dir(ifd0, TAG_IFD0, &|t| moves(t, orientation))?;
    (!entries.is_empty()).then_some(entries)
}

/// The entries a TIFF output's IFD0 takes from the EXIF block `exif` (its descriptive tags and
/// its Exif and GPS directories; not its orientation, which the TIFF writer writes itself).
pub(super) fn entries_of_block(exif: &[u8]) -> Vec<Entry> {
    let mut entries = read_ifd0(exif, false).unwrap_or_default();
    for e in &mut entries {
        if let (TAG_EXIF_IFD, Value::Dir(d)) = (e.tag, &mut e.value) {
            d.retain(|x| !COMPRESSED_ONLY.contains(&x.tag));
            if !d.is_empty() {
                for (tag, kind, count, value) in REQUIRED_IN_EXIF {
                    if !COMPRESSED_ONLY.contains(&tag) {
                        add_missing(d, (tag, kind, count, &value));
                    }
                }
            }
        }
    }
    // A directory left empty is not written.
    entries.retain(|e| !matches!(&e.value, Value::Dir(d) if d.is_empty()));
    entries
}

/// A TIFF file's own EXIF (its IFD0's descriptive tags and orientation, its Exif and GPS
/// directories) as an EXIF block for a JPEG or PNG output; `None` where it holds none of them.
pub(super) fn block_of_tiff<R: Read + Seek>(r: R) -> Option<Vec<u8>> {
    block_of(&read_ifd0(Seeker(r), true)?)
}

/// The EXIF block `exif` written anew from what moves ([`DESCRIPTIVE`], the orientation, the
/// directories less the maker note), in at most `max_len` bytes: where the maker note or a
/// thumbnail made it too big for a JPEG segment. Still too long, its longest values (a 100 kB
/// `UserComment`) are left out one by one, longest first, so that the rest (time, exposure, GPS)
/// is kept; `None` where nothing fits.
pub(super) fn rebuilt_block(exif: &[u8], max_len: usize) -> Option<Vec<u8>> {
    let mut entries = read_ifd0(exif, true)?;
    loop {
        let block = block_of(&entries)?;
        if block.len() <= max_len {
            return Some(block);
        }
        if !drop_longest(&mut entries) {
            return None;
        }
    }
}

/// Removes the longest value (over 4 bytes) among `entries` and their directories; whether there
/// was one.
fn drop_longest(entries: &mut Vec<Entry>) -> bool {
    fn longest(entries: &[Entry]) -> usize {
        entries
            .iter()
            .map(|e| match &e.value {
                Value::Data(d) => d.len(),
                Value::Dir(d) => longest(d),
            })
            .max()
            .unwrap_or(0)
    }
    fn remove(entries: &mut Vec<Entry>, len: usize) -> bool {
        if let Some(i) = entries
            .iter()
            .position(|e| matches!(&e.value, Value::Data(d) if d.len() == len))
        {
            entries.remove(i);
            return true;
        }
        entries.iter_mut().any(|e| match &mut e.value {
            Value::Dir(d) => remove(d, len),
            Value::Data(_) => false,
        })
    }
    let len = longest(entries);
    len > 4 && remove(entries, len)
}

/// A little-endian EXIF block whose IFD0 holds `entries`, and the tags EXIF requires of it
/// ([`REQUIRED_IN_BLOCK`]) where they are missing.
fn block_of(entries: &[Entry]) -> Option<Vec<u8>> {
    let mut entries = entries.to_vec();
    for (tag, kind, value) in REQUIRED_IN_BLOCK {
        add_missing(&mut entries, (tag, kind, 1, &value[..layout(kind)?.0]));
    }
    for e in &mut entries {
        if let (TAG_EXIF_IFD, Value::Dir(d)) = (e.tag, &mut e.value) {
            for (tag, kind, count, value) in REQUIRED_IN_EXIF {
                add_missing(d, (tag, kind, count, &value));
            }
        }
    }
    let mut block = b"II*\0\0\0\0\0".to_vec();
    let ifd0 = write_dir(&entries, 0, &mut block)?;
    block[4..8].copy_from_slice(&ifd0.to_le_bytes());
    Some(block)
}

/// Pads `out` (whose first byte lies at `base`) with a zero byte where it ends on an odd offset:
/// values and directories start on TIFF's word boundary.
fn align(out: &mut Vec<u8>, base: usize) {
    if (base + out.len()) % 2 == 1 {
        out.push(0);
    }
}

/// Writes the values of `entries`, then their directory (in tag order, no next directory), at the
/// end of `out`, whose first byte lies at `base` in the file; the directory's offset.
fn write_dir(entries: &[Entry], base: usize, out: &mut Vec<u8>) -> Option<u32> {
    let fields = write_values(entries, base, out)?;
    align(out, base);
    let at = u32::try_from(base + out.len()).ok()?;
    put_directory(out, fields);
    Some(at)
}

/// Appends the little-endian directory of `entries` (tag, type, count, value or offset) to
/// `out`: in tag order, as TIFF requires, and no next directory.
pub(super) fn put_directory(out: &mut Vec<u8>, mut entries: Vec<(u16, u16, u32, u32)>) {
    entries.sort_by_key(|e| e.0);
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for (tag, kind, count, value) in entries {
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&count.to_le_bytes());
        out.extend_from_slice(&value.to_le_bytes());
    }
    out.extend_from_slice(&0u32.to_le_bytes());
}

/// Writes what `entries` hold outside their 4-byte fields (longer values, pointed-to directories)
/// at the end of `out`, whose first byte lies at `base` in the file; the entries in tag order as
/// (tag, type, count, field) for the directory that holds them, the field little-endian (a short
/// value in its first bytes). `None` where an offset passes 4 GiB.
pub(super) fn write_values(
    entries: &[Entry],
    base: usize,
    out: &mut Vec<u8>,
) -> Option<Vec<(u16, u16, u32, u32)>> {
    let mut sorted: Vec<&Entry> = entries.iter().collect();
    sorted.sort_by_key(|e| e.tag);
    sorted.dedup_by_key(|e| e.tag);
    let mut fields = Vec::with_capacity(sorted.len());
    for e in sorted {
        let field = match &e.value {
            Value::Data(d) if d.len() <= 4 => {
                let mut b = [0u8; 4];
                b[..d.len()].copy_from_slice(d);
                u32::from_le_bytes(b)
            }
            Value::Data(d) => {
                align(out, base);
                let at = u32::try_from(base + out.len()).ok()?;
                out.extend_from_slice(d);
                at
            }
            Value::Dir(d) => write_dir(d, base, out)?,
        };
        fields.push((e.tag, e.kind, e.count, field));
    }
    Some(fields)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A block in either byte order: IFD0 with Make "ACME" (ASCII out of line), Orientation 6,
    /// StripOffsets (a layout tag, not moved) and the Exif pointer; the Exif directory with
    /// ExposureTime 1/250 (RATIONAL), ISO 400 (SHORT), a maker note and a pointer to an
    /// Interoperability directory holding "R98".
    fn block(big: bool) -> Vec<u8> {
        let mut e: Vec<u8> = if big { b"MM\0*" } else { b"II*\0" }.to_vec();
        let n16 = |v: u16| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let n32 = |v: u32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        e.extend_from_slice(&n32(8));
        let entry = |e: &mut Vec<u8>, tag: u16, kind: u16, count: u32, field: [u8; 4]| {
            e.extend_from_slice(&n16(tag));
            e.extend_from_slice(&n16(kind));
            e.extend_from_slice(&n32(count));
            e.extend_from_slice(&field);
        };
        let short = |v: u16| {
            let b = n16(v);
            [b[0], b[1], 0, 0]
        };
        // IFD0 at 8 (4 entries, to 62), Exif at 62 (4 entries, to 116), Interop at 116 (1 entry,
        // to 134), then "ACME\0" at 134, the rational at 140, the maker note at 148.
        e.extend_from_slice(&n16(4));
        entry(&mut e, 0x010f, 2, 5, n32(134));
        entry(&mut e, 0x0111, LONG, 1, n32(9999));
        entry(&mut e, TAG_ORIENTATION, 3, 1, short(6));
        entry(&mut e, TAG_EXIF_IFD, LONG, 1, n32(62));
        e.extend_from_slice(&n32(0));
        e.extend_from_slice(&n16(4));
        entry(&mut e, 0x829a, 5, 1, n32(140));
        entry(&mut e, 0x8827, 3, 1, short(400));
        entry(&mut e, TAG_MAKER_NOTE, 7, 8, n32(148));
        entry(&mut e, TAG_INTEROP_IFD, LONG, 1, n32(116));
        e.extend_from_slice(&n32(0));
        e.extend_from_slice(&n16(1));
        entry(&mut e, 0x0001, 2, 4, *b"R98\0");
        e.extend_from_slice(&n32(0));
        e.extend_from_slice(b"ACME\0\0");
        e.extend_from_slice(&n32(1));
        e.extend_from_slice(&n32(250));
        e.extend_from_slice(b"VENDOR!!");
        e
    }

    #[test]
    fn a_block_in_either_byte_order_moves_to_the_same_entries() {
        let (le, be) = (
            entries_of_block(&block(false)),
            entries_of_block(&block(true)),
        );
        assert_eq!(le, be);
        let tags: Vec<u16> = le.iter().map(|e| e.tag).collect();
        assert_eq!(
            tags,
            [0x010f, TAG_EXIF_IFD],
            "layout tags and the orientation stay"
        );
        let Value::Dir(exif) = &le[1].value else {
            panic!("the Exif directory");
        };
        let exposure = exif.iter().find(|e| e.tag == 0x829a).expect("exposure");
        let mut rational = 1u32.to_le_bytes().to_vec();
        rational.extend_from_slice(&250u32.to_le_bytes());
        assert_eq!(exposure.value, Value::Data(rational));
        assert!(
            exif.iter().all(|e| e.tag != TAG_MAKER_NOTE),
            "the maker note"
        );
        assert!(
            exif.iter().all(|e| e.tag != TAG_INTEROP_IFD),
            "a TIFF's Exif directory has no Interoperability directory"
        );
        // Into a block, the Interoperability directory moves.
        let big = block(true);
        let (mut r, ifd0) = Reader::open(&big[..]).expect("open");
        let all = r.dir(ifd0, TAG_IFD0, &|t| moves(t, true)).expect("dir");
        let Value::Dir(exif) = &all
            .iter()
            .find(|e| e.tag == TAG_EXIF_IFD)
            .expect("exif")
            .value
        else {
            panic!("the Exif directory");
        };
        assert!(exif.iter().any(|e| e.tag == TAG_INTEROP_IFD));
    }

    #[test]
    fn a_rebuilt_block_reads_back_as_its_source_with_the_tags_exif_requires() {
        for big in [false, true] {
            let rebuilt = rebuilt_block(&block(big), usize::MAX).expect("rebuilt");
            assert_eq!(&rebuilt[..4], b"II*\0");
            let (mut r, ifd0) = Reader::open(&rebuilt[..]).expect("open");
            let required = |t: u16| REQUIRED_IN_BLOCK.iter().any(|r| r.0 == t);
            let mut again = r
                .dir(ifd0, 0, &|t| moves(t, true) || required(t))
                .expect("reads");
            // The added tags, then the rest as the source had it.
            let count = again.len();
            again.retain(|e| !required(e.tag));
            assert_eq!(count - again.len(), 4, "IFD0's tags EXIF requires");
            let exif = again
                .iter_mut()
                .find(|e| e.tag == TAG_EXIF_IFD)
                .expect("exif");
            let Value::Dir(d) = &mut exif.value else {
                panic!("the Exif directory");
            };
            let count = d.len();
            d.retain(|e| REQUIRED_IN_EXIF.iter().all(|r| r.0 != e.tag));
            assert_eq!(
                count - d.len(),
                REQUIRED_IN_EXIF.len(),
                "the Exif directory's tags EXIF requires"
            );
            assert_eq!(again, read_ifd0(&block(big)[..], true).expect("source"));
            assert_eq!(
                super::super::metadata::exif_orientation(&rebuilt),
                Some(6),
                "the orientation moves into a block"
            );
            // Written at another base, the offsets count from there.
            let mut out = vec![0u8; 3];
            let fields = write_values(&again, 1001, &mut out).expect("written");
            let exif_at = fields.iter().find(|f| f.0 == TAG_EXIF_IFD).expect("ptr").3;
            assert_eq!(exif_at % 2, 0, "a directory on a word boundary");
            assert!(exif_at as usize >= 1001 + 3);
        }
    }

    #[test]
    fn a_block_too_long_for_a_jpeg_segment_goes_without_its_maker_note() {
        let mut b = block(false);
        let note_at = b.len() as u32;
        b.extend(std::iter::repeat_n(7u8, 70_000));
        // The maker note is the Exif directory's third entry (at 62 + 2 + 24).
        b[92..96].copy_from_slice(&70_000u32.to_le_bytes());
        b[96..100].copy_from_slice(&note_at.to_le_bytes());
        let mut jpeg = vec![0xff, 0xd8];
        jpeg.extend_from_slice(&[0xff, 0xdb, 0, 3, 9, 0xff, 0xda, 0, 2, 0xff, 0xd9]);
        let out = super::super::metadata::jpeg_with(jpeg, Some(&b), None);
        let carried = super::super::decode_metadata(&out).exif.expect("carried");
        assert!(carried.len() < 1000, "{} bytes", carried.len());
        assert_eq!(super::super::metadata::exif_orientation(&carried), Some(6));
        let tags: Vec<u16> = entries_of_block(&carried).iter().map(|e| e.tag).collect();
        assert_eq!(
            tags,
            [0x010f, TAG_EXIF_IFD],
            "the make and the Exif directory"
        );
        // The long value a UserComment instead: too long without the maker note, it goes and
        // the rest stays.
        b[88..90].copy_from_slice(&0x9286u16.to_le_bytes());
        let limit = 65533 - 6;
        let rebuilt = rebuilt_block(&b, limit).expect("fits");
        assert!(rebuilt.len() <= limit);
        let Some(Value::Dir(exif)) = entries_of_block(&rebuilt)
            .into_iter()
            .find(|e| e.tag == TAG_EXIF_IFD)
            .map(|e| e.value)
        else {
            panic!("the Exif directory");
        };
        let tags: Vec<u16> = exif.iter().map(|e| e.tag).collect();
        assert!(
            tags.contains(&0x829a) && tags.contains(&0x8827),
            "{tags:x?}"
        );
        assert!(!tags.contains(&0x9286), "{tags:x?}");
        assert!(rebuilt_block(&b, 20).is_none(), "nothing fits in 20 bytes");
    }

    #[test]
    fn broken_structures_move_nothing_or_leave_the_entry_out() {
        assert!(entries_of_block(b"II*\0").is_empty());
        assert!(entries_of_block(b"XX*\0\x08\0\0\0").is_empty());
        // IFD0 outside the block.
        let mut b = block(false);
        b[4..8].copy_from_slice(&5000u32.to_le_bytes());
        assert!(entries_of_block(&b).is_empty());
        // The make's string cut off: the make is left out, the rest moves.
        let b = block(false);
        let cut = &b[..136];
        let tags: Vec<u16> = entries_of_block(cut).iter().map(|e| e.tag).collect();
        assert_eq!(tags, [TAG_EXIF_IFD]);
        // Pointers into a directory read already are left out: the Interoperability pointer
        // back to the Exif directory, the Exif pointer to IFD0.
        let exif_of = |entries: Vec<Entry>| -> Vec<u16> {
            match entries
                .into_iter()
                .find(|e| e.tag == TAG_EXIF_IFD)
                .map(|e| e.value)
            {
                Some(Value::Dir(d)) => d.iter().map(|e| e.tag).collect(),
                _ => Vec::new(),
            }
        };
        let interop_field = 62 + 2 + 12 * 3 + 8;
        let mut b = block(false);
        b[interop_field..interop_field + 4].copy_from_slice(&62u32.to_le_bytes());
        let (mut r, ifd0) = Reader::open(&b[..]).expect("open");
        let all = r.dir(ifd0, TAG_IFD0, &|t| moves(t, true)).expect("dir");
        assert_eq!(
            exif_of(all),
            [0x829a, 0x8827],
            "no Interoperability directory"
        );
        let exif_field = 8 + 2 + 12 * 3 + 8;
        let mut b = block(false);
        b[exif_field..exif_field + 4].copy_from_slice(&8u32.to_le_bytes());
        let tags: Vec<u16> = entries_of_block(&b).iter().map(|e| e.tag).collect();
        assert_eq!(tags, [0x010f], "no Exif directory that is IFD0 again");
    }
}
