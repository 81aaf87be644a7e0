//! The check JPEG decoders skip: that the stream is all there.
//!
//! The `image` crate's JPEG decoder pads a scan that ends early with grey and reports success, so a
//! truncated file would pass as a whole frame with its lower part flat. A complete stream ends with
//! an EOI marker (`FF D9`) after its last scan. Entropy-coded data cannot hold a marker (an `FF` byte
//! in it is followed by a stuffed `00`, or is a restart marker `FF D0`-`FF D7`), and every other
//! segment carries its length, so walking the segments from SOI finds the stream's own EOI, never one
//! inside an EXIF thumbnail (which sits in an APP1 segment before the scans). Progressive files have
//! several scans with tables between them; the walk goes through all of them.
//!
//! A stream cut *between* scans and closed with an EOI marker holds only whole scans, and the
//! decoders (libjpeg too) make a frame of what they got: a progressive file's first scans give a
//! blurred, blocky frame, a sequential file coded a component a scan gives gray for colour. So the
//! walk also reads the frame and scan headers and requires, at EOI, that every component has been
//! coded: in a sequential frame by some scan, in a progressive one every coefficient down to its
//! last bit (T.81 G.1.1: spectral selection `Ss..=Se`, successive approximation to `Al = 0`).

/// How a JPEG stream is damaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Damage {
    /// The data ends before the EOI marker that follows the last scan.
    EndsEarly,
    /// A marker segment at this offset has a length field below 2.
    BadLength(usize),
    /// Scan number `scan` (from 1) stops before its last block: cut, and closed with a marker.
    ScanEndsEarly {
        /// The scan, counted from 1.
        scan: usize,
    },
    /// The stream ends (at EOI) before its scans have coded component `component` (from 1, of
    /// `components`) completely: cut between two scans and closed with an end marker.
    ScansMissing {
        /// The first component not completely coded, counted from 1.
        component: usize,
        /// The frame's components.
        components: usize,
    },
    /// Scan number `scan` holds data no encoder writes.
    Corrupt {
        /// The scan, counted from 1.
        scan: usize,
        /// What is wrong.
        why: &'static str,
    },
}

impl Damage {
    /// The message, in the words of the file's reader (one line).
    pub(super) fn message(self) -> String {
        match self {
            Damage::EndsEarly => "the JPEG data ends early (truncated file?)".to_string(),
            Damage::BadLength(at) => {
                format!("the JPEG data is damaged (a marker segment at byte {at} has no length)")
            }
            Damage::ScanEndsEarly { scan } => format!(
                "the JPEG data ends early: scan {scan} stops before its last block (a cut file \
                 closed with an end marker, or a lost piece?)"
            ),
            Damage::ScansMissing {
                component,
                components,
            } => format!(
                "the JPEG data ends early: its scans end before component {component} of \
                 {components} is complete (a file cut between two scans and closed with an end \
                 marker?)"
            ),
            Damage::Corrupt { scan, why } => {
                format!("the JPEG data is damaged: scan {scan} holds {why}")
            }
        }
    }
}

/// Start of image, end of image, start of scan, and the temporary marker: the markers that are not
/// followed by a length, with the restart markers `D0..=D7`.
const SOI: u8 = 0xd8;
const EOI: u8 = 0xd9;
const SOS: u8 = 0xda;
const TEM: u8 = 0x01;

/// Checks that `bytes`, a JPEG stream starting with SOI (`FF D8`), runs to the EOI marker after its
/// last scan. Bytes after the EOI (some cameras append data) are not looked at.
/// At EOI the frame's components must all be coded, and each Huffman-coded scan's data must be
/// long enough for the bits its blocks take at the least ([`Coverage`]): a header claiming a
/// frame far larger than its data is refused before the frame is allocated.
pub(super) fn check_complete(bytes: &[u8]) -> Result<(), Damage> {
    let mut coverage: Option<Coverage> = None;
    let mut followed = true;
    // The last scan's data start, its fewest bits, and its number from 1.
    let mut open_scan: Option<(usize, u64, usize)> = None;
    let mut scans = 0;
    for segment in Segments::of(bytes) {
        let Segment { marker, body, at } = segment?;
        if let Some((start, bits, scan)) = open_scan.take() {
            if (at.saturating_sub(start) as u64) * 8 < bits {
                return Err(Damage::ScanEndsEarly { scan });
            }
        }
        match marker {
            EOI => {
                return match coverage
                    .filter(|_| followed)
                    .and_then(|c| c.first_incomplete())
                {
                    Some((component, components)) => Err(Damage::ScansMissing {
                        component: component + 1,
                        components,
                    }),
                    None => Ok(()),
                };
            }
            SOS => {
                scans += 1;
                if let Some(c) = coverage.as_mut().filter(|_| followed) {
                    let start = body.as_ptr() as usize - bytes.as_ptr() as usize + body.len();
                    open_scan = Some((start, c.scan(body), scans));
                }
            }
            // Hierarchical streams (DHP, then several frames) are not followed.
            DHP => followed = false,
            // A frame header: every SOFn but DHT (C4), JPG (C8) and DAC (CC).
            0xc0..=0xcf if !matches!(marker, 0xc4 | 0xc8 | 0xcc) => {
                if coverage.is_some() {
                    followed = false; // a second frame: hierarchical
                }
                coverage = Coverage::of_frame(marker, body);
            }
            _ => {}
        }
    }
    Err(Damage::EndsEarly)
}

/// The hierarchical progression's marker (define hierarchical progression).
const DHP: u8 = 0xde;
/// A coefficient no scan has coded yet, in [`Coverage::lowest`].
const NOT_CODED: u8 = u8::MAX;
/// Coefficients of an 8x8 block.
const COEFFICIENTS: usize = 64;

/// What a frame's scans have coded so far: per component (by its id), the lowest bit each
/// coefficient has been coded to (a progressive scan's `Al`), [`NOT_CODED`] before any scan.
struct Coverage {
    ids: Vec<u8>,
    lowest: Vec<[u8; COEFFICIENTS]>,
    /// Spectral selection and successive approximation apply (SOF2, SOF10); in a sequential frame
    /// a scan codes its components whole, whatever its `Ss`, `Se` and `Al` fields say.
    progressive: bool,
    /// Huffman coding (SOF0-2), whose codes are at least a bit long; arithmetic coding can code a
    /// block in less than a bit.
    huffman: bool,
    /// Per component, its blocks in an MCU (`H x V`) and its own blocks (T.81 A.1.1); the MCUs of
    /// an interleaved scan. Zero where the height comes later (a DNL segment).
    mcu_blocks: Vec<usize>,
    own_blocks: Vec<usize>,
    mcus: usize,
}

/// A component's blocks across and down (T.81 A.1.1: its own size `ceil(X * H / Hmax)` by
/// `ceil(Y * V / Vmax)`, in 8 x 8 blocks, not padded to the MCU), for a `width` x `height` frame
/// whose largest sampling factors are `hmax`, `vmax`.
pub(super) fn component_blocks(
    (width, height): (usize, usize),
    (h, v): (usize, usize),
    (hmax, vmax): (usize, usize),
) -> (usize, usize) {
    (
        (width * h).div_ceil(hmax).div_ceil(8),
        (height * v).div_ceil(vmax).div_ceil(8),
    )
}

/// The MCUs across and down of an interleaved scan of a `width` x `height` frame (T.81 A.2.3).
pub(super) fn mcus(
    (width, height): (usize, usize),
    (hmax, vmax): (usize, usize),
) -> (usize, usize) {
    (width.div_ceil(8 * hmax), height.div_ceil(8 * vmax))
}

/// The fewest bits a Huffman-coded block takes in a sequential scan (its DC code and an
/// end-of-block code, at least a bit each) and in a progressive DC scan (a code, or a refinement
/// bit); a progressive AC scan can code a run of 32767 blocks in one code.
const SEQUENTIAL_BLOCK_BITS: u64 = 2;
const PROGRESSIVE_DC_BLOCK_BITS: u64 = 1;

impl Coverage {
    /// The coverage of a sequential or progressive frame (Huffman or arithmetic), from its header;
    /// `None` for lossless and differential frames, and for a header too short to read (the
    /// decoder speaks for it).
    fn of_frame(marker: u8, body: &[u8]) -> Option<Self> {
        if !matches!(marker, 0xc0..=0xc2 | 0xc9 | 0xca) {
            return None;
        }
        let height = usize::from(u16::from_be_bytes([*body.get(1)?, *body.get(2)?]));
        let width = usize::from(u16::from_be_bytes([*body.get(3)?, *body.get(4)?]));
        let n = *body.get(5)? as usize;
        let components = (0..n)
            .map(|c| {
                let (id, hv) = (*body.get(6 + 3 * c)?, *body.get(7 + 3 * c)?);
                Some((id, usize::from(hv >> 4).max(1), usize::from(hv & 15).max(1)))
            })
            .collect::<Option<Vec<(u8, usize, usize)>>>()?;
        let hmax = components.iter().map(|c| c.1).max().unwrap_or(1);
        let vmax = components.iter().map(|c| c.2).max().unwrap_or(1);
        Some(Coverage {
            lowest: vec![[NOT_CODED; COEFFICIENTS]; n],
            ids: components.iter().map(|c| c.0).collect(),
            progressive: matches!(marker, 0xc2 | 0xca),
            huffman: matches!(marker, 0xc0..=0xc2),
            mcu_blocks: components.iter().map(|c| c.1 * c.2).collect(),
            own_blocks: components
                .iter()
                .map(|&(_, h, v)| {
                    let (bw, bh) = component_blocks((width, height), (h, v), (hmax, vmax));
                    bw * bh
                })
                .collect(),
            mcus: {
                let (mw, mh) = mcus((width, height), (hmax, vmax));
                mw * mh
            },
        })
    }

    /// Records what a scan header says its scan codes, and gives the fewest bits its data can
    /// take; a header naming no frame component or coefficients past 63 records nothing and
    /// bounds nothing (the entropy walk and the decoders refuse it).
    fn scan(&mut self, body: &[u8]) -> u64 {
        let Some(&n) = body.first() else { return 0 };
        let n = n as usize;
        let (Some(&ss), Some(&se), Some(&a)) = (
            body.get(1 + 2 * n),
            body.get(2 + 2 * n),
            body.get(3 + 2 * n),
        ) else {
            return 0;
        };
        let (range, al) = if self.progressive {
            (ss as usize..=se as usize, a & 15)
        } else {
            (0..=COEFFICIENTS - 1, 0)
        };
        if *range.end() >= COEFFICIENTS {
            return 0;
        }
        let mut indices = Vec::with_capacity(n);
        for c in 0..n {
            let Some(&id) = body.get(1 + 2 * c) else {
                return 0;
            };
            let Some(k) = self.ids.iter().position(|&i| i == id) else {
                return 0;
            };
            for bit in &mut self.lowest[k][range.clone()] {
                *bit = al;
            }
            indices.push(k);
        }
        // An interleaved scan codes whole MCUs (padding blocks too), a scan of one component its
        // own blocks.
        let blocks = match indices[..] {
            [k] => self.own_blocks[k],
            _ => self.mcus * indices.iter().map(|&k| self.mcu_blocks[k]).sum::<usize>(),
        } as u64;
        let per_block = match (self.huffman, self.progressive, ss) {
            (false, _, _) => 0,
            (true, false, _) => SEQUENTIAL_BLOCK_BITS,
            (true, true, 0) => PROGRESSIVE_DC_BLOCK_BITS,
            (true, true, _) => 0,
        };
        blocks * per_block
    }

    /// The first component (index, and the frame's count) some coefficient of which is not coded
    /// down to bit 0.
    fn first_incomplete(&self) -> Option<(usize, usize)> {
        let k = self.lowest.iter().position(|c| c.iter().any(|&b| b != 0))?;
        Some((k, self.ids.len()))
    }
}

/// A marker the walk from SOI meets, and its segment's body (empty for the markers without a
/// length; cut short where the data ends inside it).
pub(super) struct Segment<'a> {
    pub(super) marker: u8,
    pub(super) body: &'a [u8],
    /// Where its marker (`FF`) is.
    pub(super) at: usize,
}

/// The walk over a stream's markers after SOI, segment by segment by their lengths, passing over
/// each scan's entropy-coded data, up to and including EOI. Where the data ends early or a length is
/// damaged it yields that error, and ends.
pub(super) struct Segments<'a> {
    bytes: &'a [u8],
    /// Where the next marker is looked for.
    at: usize,
    /// The last segment was a scan's header: its entropy-coded data comes first.
    in_scan: bool,
    done: bool,
}

impl<'a> Segments<'a> {
    pub(super) fn of(bytes: &'a [u8]) -> Self {
        Segments {
            bytes,
            at: 2,
            in_scan: false,
            done: false,
        }
    }

    fn fail(&mut self, damage: Damage) -> Option<Result<Segment<'a>, Damage>> {
        self.done = true;
        Some(Err(damage))
    }
}

impl<'a> Iterator for Segments<'a> {
    type Item = Result<Segment<'a>, Damage>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let bytes = self.bytes;
        if self.at > bytes.len() {
            return self.fail(Damage::EndsEarly);
        }
        let Some(at) = next_marker(bytes, self.at, self.in_scan) else {
            return self.fail(Damage::EndsEarly);
        };
        let marker = bytes[at + 1];
        let i = at + 2;
        self.in_scan = false;
        if matches!(marker, EOI | SOI | TEM | 0xd0..=0xd7) {
            self.done = marker == EOI;
            self.at = i;
            return Some(Ok(Segment {
                marker,
                body: &[],
                at,
            }));
        }
        let len = match bytes.get(i..i + 2) {
            Some(&[hi, lo]) => u16::from_be_bytes([hi, lo]) as usize,
            _ => return self.fail(Damage::EndsEarly),
        };
        if len < 2 {
            return self.fail(Damage::BadLength(at));
        }
        self.at = i + len;
        self.in_scan = marker == SOS;
        let body = &bytes[(i + 2).min(bytes.len())..self.at.min(bytes.len())];
        Some(Ok(Segment { marker, body, at }))
    }
}

/// Why the pure-Rust decoder cannot read a JPEG stream whose frame header (SOFn) is `marker` with
/// sample `precision`: it reads Huffman-coded baseline, extended (8-bit) and progressive JPEG.
fn unsupported_frame(marker: u8, precision: u8) -> Option<&'static str> {
    match marker {
        0xc9..=0xcb | 0xcd..=0xcf => Some(
            "arithmetic-coded JPEG, which the default build does not decode (`jpegtran -optimize IN \
             OUT` re-codes it with Huffman tables, losslessly; the `turbojpeg` build reads it)",
        ),
        0xc3 | 0xc7 => Some("lossless JPEG (SOF3), which plumbline does not decode"),
        0xc5 | 0xc6 => Some("hierarchical JPEG, which plumbline does not decode"),
        0xc0..=0xc2 if precision != 8 => Some(
            "a JPEG of 12-bit samples, which plumbline does not decode (it reads 8-bit JPEG; 16-bit \
             TIFF or PNG keep the depth)",
        ),
        _ => None,
    }
}

/// Why the default build cannot decode `bytes` (a JPEG stream starting with SOI), from its first
/// frame header; `None` where it can, or where no frame header is found before the first scan
/// (the decoder then says what is wrong).
pub(super) fn unsupported_coding(bytes: &[u8]) -> Option<&'static str> {
    for segment in Segments::of(bytes) {
        let Segment { marker, body, .. } = segment.ok()?;
        match marker {
            EOI | SOS => return None,
            // A frame header: every SOFn but DHT (C4), JPG (C8) and DAC (CC).
            0xc0..=0xcf if !matches!(marker, 0xc4 | 0xc8 | 0xcc) => {
                return unsupported_frame(marker, *body.first()?);
            }
            _ => {}
        }
    }
    None
}

/// The offset of the next marker's `FF` at or after `from`, or `None` if the data ends first. Fill
/// bytes (`FF FF ...`) before a marker are skipped. Inside entropy-coded data (`in_scan`) a stuffed
/// `FF 00` and the restart markers belong to the scan; between segments, stray bytes are passed
/// over, as decoders do.
fn next_marker(bytes: &[u8], from: usize, in_scan: bool) -> Option<usize> {
    let mut i = from;
    loop {
        let ff = i + bytes.get(i..)?.iter().position(|&b| b == 0xff)?;
        match *bytes.get(ff + 1)? {
            0xff => i = ff + 1,
            0x00 => i = ff + 2,
            0xd0..=0xd7 if in_scan => i = ff + 2,
            _ => return Some(ff),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A marker segment with a length and `body`.
    fn segment(marker: u8, body: &[u8]) -> Vec<u8> {
        let mut out = vec![0xff, marker];
        out.extend_from_slice(&((body.len() + 2) as u16).to_be_bytes());
        out.extend_from_slice(body);
        out
    }

    /// SOI, a table, and a scan whose entropy data holds stuffed bytes and a restart marker.
    fn stream(scans: usize) -> Vec<u8> {
        let mut out = vec![0xff, SOI];
        out.extend(segment(0xdb, &[0; 65]));
        out.extend(segment(0xc2, &[8, 0, 16, 0, 16, 1, 1, 0x11, 0]));
        for _ in 0..scans {
            out.extend(segment(0xc4, &[0; 20]));
            out.extend(segment(SOS, &[1, 1, 0, 0, 63, 0]));
            out.extend_from_slice(&[0x12, 0xff, 0x00, 0x34, 0xff, 0xd3, 0x56, 0xff, 0x00, 0x78]);
            // Fill bytes before the next marker.
            out.extend_from_slice(&[0xff, 0xff]);
        }
        out.extend_from_slice(&[0xff, EOI]);
        out
    }

    #[test]
    fn whole_streams_pass_and_every_cut_is_caught() {
        for scans in [1, 3] {
            let whole = stream(scans);
            assert_eq!(check_complete(&whole), Ok(()));
            // Trailing bytes after EOI are someone else's business.
            let mut trailing = whole.clone();
            trailing.extend_from_slice(b"trailer\xff\xd8");
            assert_eq!(check_complete(&trailing), Ok(()));
            for cut in 2..whole.len() {
                assert_eq!(
                    check_complete(&whole[..cut]),
                    Err(Damage::EndsEarly),
                    "{scans} scan(s) cut at {cut}"
                );
            }
        }
    }

    #[test]
    fn a_thumbnails_eoi_is_not_the_streams() {
        let thumbnail = stream(1);
        let mut app1 = b"Exif\0\0".to_vec();
        app1.extend_from_slice(&thumbnail);
        let main = stream(2);
        let mut whole = main[..2].to_vec();
        whole.extend(segment(0xe1, &app1));
        whole.extend_from_slice(&main[2..]);
        assert_eq!(check_complete(&whole), Ok(()));
        let thumb_end = 2 + 4 + app1.len();
        for cut in [thumb_end, thumb_end + 10, whole.len() - 2, whole.len() - 1] {
            assert_eq!(check_complete(&whole[..cut]), Err(Damage::EndsEarly));
        }
    }

    #[test]
    fn the_frame_header_tells_the_codings_the_decoder_lacks() {
        let with_frame = |marker: u8, precision: u8| {
            let mut s = vec![0xff, SOI];
            s.extend(segment(0xe0, b"JFIF\0\x01\x01"));
            s.extend(segment(0xdb, &[0; 65]));
            s.extend(segment(marker, &[precision, 0, 8, 0, 8, 1, 1, 0x11, 0]));
            s.extend(segment(SOS, &[1, 1, 0, 0, 63, 0]));
            s.extend([0x12, 0x34, 0xff, EOI]);
            s
        };
        for marker in [0xc0, 0xc1, 0xc2] {
            assert_eq!(unsupported_coding(&with_frame(marker, 8)), None);
            let twelve = unsupported_coding(&with_frame(marker, 12)).expect("12-bit");
            assert!(twelve.contains("12-bit"), "{twelve}");
        }
        for marker in [0xc9, 0xca, 0xcb, 0xcd, 0xce, 0xcf] {
            let why = unsupported_coding(&with_frame(marker, 8)).expect("arithmetic");
            assert!(
                why.contains("arithmetic") && why.contains("jpegtran"),
                "{why}"
            );
        }
        let lossless = unsupported_coding(&with_frame(0xc3, 8)).expect("lossless");
        assert!(lossless.contains("lossless"));
        // Tables (DHT C4, DAC CC) are not frame headers; a cut stream gives no verdict.
        assert_eq!(unsupported_coding(&with_frame(0xc4, 8)), None);
        assert_eq!(unsupported_coding(&with_frame(0xc9, 8)[..30]), None);
    }

    /// SOI, a frame header of `marker` with components 1..=`n` (1x1 sampling), and one scan per
    /// `(components, Ss, Se, Ah/Al byte)`, each with 4 bytes of entropy data, then EOI.
    fn frame_with_scans(marker: u8, n: u8, scans: &[(&[u8], u8, u8, u8)]) -> Vec<u8> {
        let mut out = vec![0xff, SOI];
        let mut sof = vec![8, 0, 16, 0, 16, n];
        for c in 1..=n {
            sof.extend([c, 0x11, 0]);
        }
        out.extend(segment(marker, &sof));
        for (components, ss, se, a) in scans {
            let mut sos = vec![components.len() as u8];
            for &c in *components {
                sos.extend([c, 0]);
            }
            sos.extend([*ss, *se, *a]);
            out.extend(segment(SOS, &sos));
            // Enough data for any scan of the 16 x 16 frame (12 blocks at 2 bits).
            out.extend_from_slice(&[0x12, 0x34, 0x56, 0x78]);
        }
        out.extend_from_slice(&[0xff, EOI]);
        out
    }

    #[test]
    fn scans_must_code_every_component_to_its_last_bit() {
        let missing = |component, components| {
            Err(Damage::ScansMissing {
                component,
                components,
            })
        };
        // Sequential: every component in some scan, interleaved or not; Ss, Se and Al are not
        // looked at (some encoders write junk there).
        let all: &[u8] = &[1, 2, 3];
        assert_eq!(
            check_complete(&frame_with_scans(0xc0, 3, &[(all, 0, 63, 0)])),
            Ok(())
        );
        let split = [
            (&[1u8][..], 0, 0, 0),
            (&[2u8][..], 5, 9, 3),
            (&[3u8][..], 0, 63, 0),
        ];
        assert_eq!(check_complete(&frame_with_scans(0xc1, 3, &split)), Ok(()));
        assert_eq!(
            check_complete(&frame_with_scans(0xc0, 3, &split[..1])),
            missing(2, 3)
        );
        assert_eq!(
            check_complete(&frame_with_scans(0xc0, 1, &[])),
            missing(1, 1)
        );
        // Progressive (libjpeg's default script for one component): DC at Al 1 and its refinement,
        // AC bands at Al 2 / 1 and their refinements down to Al 0.
        let c: &[u8] = &[1];
        let script = [
            (c, 0, 0, 0x01),
            (c, 1, 5, 0x02),
            (c, 6, 63, 0x02),
            (c, 1, 63, 0x21),
            (c, 0, 0, 0x10),
            (c, 1, 63, 0x10),
        ];
        for marker in [0xc2, 0xca] {
            assert_eq!(
                check_complete(&frame_with_scans(marker, 1, &script)),
                Ok(())
            );
            for cut in 1..script.len() {
                assert_eq!(
                    check_complete(&frame_with_scans(marker, 1, &script[..cut])),
                    missing(1, 1),
                    "{cut} scans"
                );
            }
        }
        // A second component never coded past its DC.
        let two = [(&[1u8, 2][..], 0, 0, 0), (&[1u8][..], 1, 63, 0)];
        assert_eq!(
            check_complete(&frame_with_scans(0xc2, 2, &two)),
            missing(2, 2)
        );
        // Lossless and hierarchical streams are not followed; a scan naming an unknown component
        // records nothing.
        assert_eq!(check_complete(&frame_with_scans(0xc3, 1, &[])), Ok(()));
        let unknown = [(&[7u8][..], 0, 63, 0)];
        assert_eq!(
            check_complete(&frame_with_scans(0xc0, 1, &unknown)),
            missing(1, 1)
        );
        assert!(Damage::ScansMissing {
            component: 2,
            components: 3
        }
        .message()
        .contains("component 2 of 3"));
    }

    #[test]
    fn a_scan_too_short_for_its_blocks_is_refused_before_decoding() {
        // A frame header claiming 9000 x 9000 over a few bytes of data (a forged or damaged
        // size): 1.27 M blocks at 2 bits at the least (a DC code and an end-of-block code).
        let with_size = |marker: u8, side: u16, data: usize, scan: &[u8]| {
            let mut s = vec![0xff, SOI];
            let [hi, lo] = side.to_be_bytes();
            s.extend(segment(marker, &[8, hi, lo, hi, lo, 1, 1, 0x11, 0]));
            s.extend(segment(SOS, scan));
            s.extend(std::iter::repeat_n(0x55, data));
            s.extend_from_slice(&[0xff, EOI]);
            s
        };
        let sequential = [1, 1, 0, 0, 63, 0];
        let blocks = 9000usize.div_ceil(8).pow(2);
        let least = (blocks * 2).div_ceil(8);
        assert_eq!(
            check_complete(&with_size(0xc0, 9000, least - 1, &sequential)),
            Err(Damage::ScanEndsEarly { scan: 1 })
        );
        assert_eq!(
            check_complete(&with_size(0xc0, 9000, least, &sequential)),
            Ok(())
        );
        // A progressive DC scan takes a bit a block; an AC scan may code its blocks in a few codes
        // (end-of-band runs), and arithmetic coding in less than a bit a block: not bounded.
        let dc = [1, 1, 0, 0, 0, 0];
        assert_eq!(
            check_complete(&with_size(0xc2, 9000, blocks.div_ceil(8) - 1, &dc)),
            Err(Damage::ScanEndsEarly { scan: 1 })
        );
        let mut dc_then_ac = with_size(0xc2, 9000, blocks.div_ceil(8), &dc);
        let eoi = dc_then_ac.len() - 2;
        dc_then_ac.splice(
            eoi..eoi,
            segment(SOS, &[1, 1, 0, 1, 63, 0]).into_iter().chain([0x12]),
        );
        assert_eq!(check_complete(&dc_then_ac), Ok(()));
        assert_eq!(
            check_complete(&with_size(0xc9, 9000, 10, &sequential)),
            Ok(())
        );
    }

    #[test]
    fn bad_lengths_and_stray_bytes() {
        let mut bad = vec![0xff, SOI, 0xff, 0xdb, 0x00, 0x01, 0xff, EOI];
        assert_eq!(check_complete(&bad), Err(Damage::BadLength(2)));
        // A length running past the end.
        bad[5] = 0x40;
        assert_eq!(check_complete(&bad), Err(Damage::EndsEarly));
        // Stray bytes and fill bytes between segments are passed over.
        let mut stray = stream(1);
        stray.splice(2..2, [0x00, 0x12, 0xff, 0xff]);
        assert_eq!(check_complete(&stray), Ok(()));
        assert!(Damage::EndsEarly.message().contains("ends early"));
    }
}
