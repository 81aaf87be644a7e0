//! The second check JPEG decoders skip: that every scan codes all of its blocks.
//!
//! A stream cut inside a scan and closed with an EOI marker (common advice for "repairing" a cut
//! file; file carvers do it too), or one with a lost sector zeroed in the middle, passes the walk
//! to EOI ([`super::jpeg::check_complete`]), and the decoders pad what is missing with grey and
//! report success. libjpeg notices: its Huffman decoder meets a marker before the scan's last
//! block ("premature end of data segment"), an invalid code, or a restart marker out of sequence.
//! This module does the same walk without the pixels: it decodes the Huffman symbols of every
//! scan (sequential, and progressive: DC first and refinement, AC first and refinement with the
//! nonzero history the refinement bits depend on), counts the blocks each scan must code (ITU-T
//! T.81 A.2: an interleaved scan's MCUs over the padded frame, a one-component scan's blocks over
//! that component's own size), and checks the restart markers' sequence. It neither dequantises
//! nor transforms, so it costs a fraction of a decode.
//!
//! Tolerated, as libjpeg tolerates them (it only warns): up to [`MAX_EXTRANEOUS_BYTES`] extraneous
//! bytes between a scan's last block and the next marker, which some webcams write (more are a
//! scan decoded out of step). A flipped bit that keeps the Huffman codes in step (a coefficient
//! changed) cannot be seen without the picture, by this walk or by libjpeg. Not checked: arithmetic-coded scans (the
//! default build refuses them by name; the `turbojpeg` build's decoder reports their damage) and
//! frames whose height comes later in a DNL segment.

use super::jpeg::{component_blocks, mcus, Damage, Segment, Segments};

/// The markers this walk reads: Huffman tables, restart interval, start of scan, and the Huffman
/// frame headers (baseline, extended sequential, progressive).
const DHT: u8 = 0xc4;
const DRI: u8 = 0xdd;
const SOS: u8 = 0xda;
const SOF_BASELINE: u8 = 0xc0;
const SOF_EXTENDED: u8 = 0xc1;
const SOF_PROGRESSIVE: u8 = 0xc2;

/// Bits a Huffman code is looked up by at once; longer codes (to 16 bits) take the slow path.
const LOOKUP_BITS: u32 = 9;

/// Bytes tolerated between a scan's (or restart interval's) last block and the marker after it.
/// libjpeg only warns of them ("N extraneous bytes before marker"), and some webcams write a byte
/// or two; a scan decoded out of step after a lost piece leaves hundreds, after one flipped bit
/// as few as a dozen or two. Measured on single-bit flips of the project's photos (600 each,
/// seeded): 64 let through half the flips that 4 refuses, and 0 refuses only one more.
const MAX_EXTRANEOUS_BYTES: usize = 4;

/// The last coefficient index of a block (zig-zag order).
const LAST_COEFFICIENT: usize = 63;

/// A Huffman table (T.81 C and F.2.2.3): a lookup of the first [`LOOKUP_BITS`] bits for the short
/// codes, and the largest code of each length for the long ones.
#[derive(Clone)]
struct Huffman {
    /// `(length, symbol)` by the next [`LOOKUP_BITS`] bits; length 0 where the code is longer.
    fast: Vec<(u8, u8)>,
    /// For AC tables: `(bits, symbol)` by the next [`LOOKUP_BITS`] bits, `bits` counting the code
    /// and the value bits after it (the symbol's low nibble); 0 where they do not fit.
    fast_ac: Vec<(u8, u8)>,
    /// The largest code of each length 1..=16 (index = length), -1 where there is none.
    max_code: [i32; 17],
    /// The symbol index of the first code of each length, minus that code.
    offset: [i32; 17],
    symbols: Vec<u8>,
}

impl Huffman {
    /// The table of a DHT entry: the count of codes of each length 1..=16 and the symbols.
    fn new(counts: &[u8; 16], symbols: &[u8]) -> Option<Self> {
        let mut fast = vec![(0u8, 0u8); 1 << LOOKUP_BITS];
        let mut max_code = [-1i32; 17];
        let mut offset = [0i32; 17];
        let mut code = 0i32;
        let mut k = 0usize;
        for len in 1..=16usize {
            let n = counts[len - 1] as usize;
            offset[len] = k as i32 - code;
            for _ in 0..n {
                if code >= 1 << len {
                    return None; // more codes than the length holds
                }
                let symbol = *symbols.get(k)?;
                if len as u32 <= LOOKUP_BITS {
                    let shift = LOOKUP_BITS - len as u32;
                    let first = (code as usize) << shift;
                    for e in &mut fast[first..first + (1 << shift)] {
                        *e = (len as u8, symbol);
                    }
                }
                code += 1;
                k += 1;
            }
            if n > 0 {
                max_code[len] = code - 1;
            }
            code <<= 1;
        }
        let fast_ac = fast
            .iter()
            .map(|&(len, symbol)| {
                let total = len as u32 + (symbol & 15) as u32;
                if len > 0 && total <= LOOKUP_BITS {
                    (total as u8, symbol)
                } else {
                    (0, 0)
                }
            })
            .collect();
        Some(Huffman {
            fast,
            fast_ac,
            max_code,
            offset,
            symbols: symbols[..k].to_vec(),
        })
    }
}

/// What went wrong inside a scan.
enum ScanError {
    /// A marker (or the end of the data) came before the scan's last block.
    Premature,
    /// The data cannot be a valid scan.
    Corrupt(&'static str),
}

/// The entropy-coded bits of a scan, with the stuffed `00` after each `FF` removed. Past the
/// marker that ends the data it gives zero bits, counted, so that a code looked ahead of the end
/// is no error but a bit taken from there is.
struct Bits<'a> {
    data: &'a [u8],
    pos: usize,
    acc: u64,
    /// Bits held in `acc`, from its top.
    held: u32,
    /// How many of the held bits (the last ones) are the zeros given past the end.
    padding: u32,
    /// Where the marker that ends the data starts (its `FF`), once met.
    marker: Option<usize>,
}

impl<'a> Bits<'a> {
    fn new(data: &'a [u8], pos: usize) -> Self {
        Bits {
            data,
            pos,
            acc: 0,
            held: 0,
            padding: 0,
            marker: None,
        }
    }

    fn fill(&mut self) {
        // Eight bytes at a time where none of them is an `FF`: the common case.
        while self.held <= 56 && self.marker.is_none() {
            let Some(word) = self
                .data
                .get(self.pos..self.pos + 8)
                .and_then(|c| <[u8; 8]>::try_from(c).ok())
                .map(u64::from_be_bytes)
            else {
                break;
            };
            if has_ff_byte(word) {
                break;
            }
            let n = (64 - self.held) / 8;
            self.acc |= (word >> (64 - 8 * n)) << (64 - self.held - 8 * n);
            self.held += 8 * n;
            self.pos += n as usize;
        }
        while self.held <= 56 {
            let byte = if self.marker.is_some() {
                self.padding += 8;
                0
            } else {
                match self.data.get(self.pos) {
                    None => {
                        self.marker = Some(self.pos);
                        continue;
                    }
                    Some(&0xff) => match self.data.get(self.pos + 1) {
                        Some(0x00) => {
                            self.pos += 2;
                            0xff
                        }
                        // Fill bytes before a marker.
                        Some(0xff) => {
                            self.pos += 1;
                            continue;
                        }
                        _ => {
                            self.marker = Some(self.pos);
                            continue;
                        }
                    },
                    Some(&b) => {
                        self.pos += 1;
                        b
                    }
                }
            };
            self.acc |= (byte as u64) << (56 - self.held);
            self.held += 8;
        }
    }

    /// The next `n` (<= 16) bits, not taken.
    fn peek(&mut self, n: u32) -> u32 {
        if self.held < n {
            self.fill();
        }
        (self.acc >> (64 - n)) as u32
    }

    fn skip(&mut self, n: u32) -> Result<(), ScanError> {
        if self.held < n {
            self.fill();
        }
        self.acc <<= n;
        self.held -= n;
        if self.held < self.padding {
            return Err(ScanError::Premature);
        }
        Ok(())
    }

    /// Takes `n` (<= 16) bits.
    fn take(&mut self, n: u32) -> Result<u32, ScanError> {
        if n == 0 {
            return Ok(0);
        }
        let v = self.peek(n);
        self.skip(n)?;
        Ok(v)
    }

    /// Decodes one Huffman symbol.
    fn symbol(&mut self, t: &Huffman) -> Result<u8, ScanError> {
        let (len, symbol) = t.fast[self.peek(LOOKUP_BITS) as usize];
        if len > 0 {
            self.skip(len as u32)?;
            return Ok(symbol);
        }
        let bits = self.peek(16) as i32;
        for len in (LOOKUP_BITS as usize + 1)..=16 {
            let code = bits >> (16 - len);
            if code <= t.max_code[len] {
                self.skip(len as u32)?;
                let index = (t.offset[len] + code) as usize;
                return t
                    .symbols
                    .get(index)
                    .copied()
                    .ok_or(ScanError::Corrupt("a Huffman code outside its table"));
            }
        }
        if self.marker.is_some() && self.held.saturating_sub(self.padding) < 16 {
            return Err(ScanError::Premature);
        }
        Err(ScanError::Corrupt("an invalid Huffman code"))
    }

    /// Drops the bits to the byte boundary, passes over the bytes before the next marker, and
    /// returns that marker's offset. More than [`MAX_EXTRANEOUS_BYTES`] of them is an error: the
    /// blocks ran out before the data did (a lost piece zeroed or overwritten, decoded out of step).
    fn skip_to_marker(&mut self) -> Result<usize, ScanError> {
        // Whole bytes held past the last block's bits (its byte's padding bits are dropped).
        let mut extra = ((self.held - self.padding) / 8) as usize;
        loop {
            if let Some(m) = self.marker {
                return if extra > MAX_EXTRANEOUS_BYTES {
                    Err(ScanError::Corrupt(
                        "data after its last block (a lost or overwritten piece, decoded out of step?)",
                    ))
                } else {
                    Ok(m)
                };
            }
            self.held = 0;
            self.padding = 0;
            self.acc = 0;
            self.fill();
            extra += ((self.held - self.padding) / 8) as usize;
        }
    }

    /// Restarts after the restart marker at `marker`: the bits begin again after it.
    fn restart(&mut self, marker: usize) {
        *self = Bits::new(self.data, marker + 2);
    }
}

/// Whether a byte of `word` is `FF` (a zero byte of its complement, by the usual bit trick).
fn has_ff_byte(word: u64) -> bool {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGHS: u64 = 0x8080_8080_8080_8080;
    let x = !word;
    x.wrapping_sub(ONES) & !x & HIGHS != 0
}

/// One frame component.
#[derive(Clone, Copy)]
struct Component {
    id: u8,
    h: usize,
    v: usize,
    /// Its blocks across and down (T.81 A.1.1: its own size, not padded to the MCU).
    blocks_w: usize,
    blocks_h: usize,
}

/// The frame header's sampling: the components and the MCUs of an interleaved scan.
struct Frame {
    components: Vec<Component>,
    mcus_w: usize,
    mcus_h: usize,
    progressive: bool,
    /// Per component, the coefficients (zig-zag bit k) already nonzero in each block: what an AC
    /// refinement scan's correction bits depend on.
    nonzero: Vec<Vec<u64>>,
}

fn frame_of(marker: u8, body: &[u8]) -> Option<Frame> {
    let height = u16::from_be_bytes([*body.get(1)?, *body.get(2)?]) as usize;
    let width = u16::from_be_bytes([*body.get(3)?, *body.get(4)?]) as usize;
    let n = *body.get(5)? as usize;
    if height == 0 || width == 0 || n == 0 {
        return None; // a DNL height, or a header the decoder refuses itself
    }
    let mut raw = Vec::with_capacity(n);
    for c in 0..n {
        let at = 6 + 3 * c;
        let (id, hv) = (*body.get(at)?, *body.get(at + 1)?);
        let (h, v) = ((hv >> 4) as usize, (hv & 15) as usize);
        if !(1..=4).contains(&h) || !(1..=4).contains(&v) {
            return None;
        }
        raw.push((id, h, v));
    }
    let hmax = raw.iter().map(|c| c.1).max()?;
    let vmax = raw.iter().map(|c| c.2).max()?;
    let components: Vec<Component> = raw
        .iter()
        .map(|&(id, h, v)| {
            let (blocks_w, blocks_h) = component_blocks((width, height), (h, v), (hmax, vmax));
            Component {
                id,
                h,
                v,
                blocks_w,
                blocks_h,
            }
        })
        .collect();
    let progressive = marker == SOF_PROGRESSIVE;
    let nonzero = if progressive {
        components
            .iter()
            .map(|c| vec![0u64; c.blocks_w * c.blocks_h])
            .collect()
    } else {
        Vec::new()
    };
    let (mcus_w, mcus_h) = mcus((width, height), (hmax, vmax));
    Some(Frame {
        components,
        mcus_w,
        mcus_h,
        progressive,
        nonzero,
    })
}

/// A scan header: per scan component its index in the frame and its DC and AC tables, and the
/// spectral selection and successive approximation.
struct Scan {
    components: Vec<(usize, usize, usize)>,
    ss: usize,
    se: usize,
    ah: u8,
}

fn scan_of(body: &[u8], frame: &Frame) -> Option<Scan> {
    let n = *body.first()? as usize;
    let mut components = Vec::with_capacity(n);
    for c in 0..n {
        let (id, tables) = (*body.get(1 + 2 * c)?, *body.get(2 + 2 * c)?);
        let index = frame.components.iter().position(|f| f.id == id)?;
        components.push((index, (tables >> 4) as usize, (tables & 15) as usize));
    }
    let at = 1 + 2 * n;
    let (ss, se, a) = (
        *body.get(at)? as usize,
        *body.get(at + 1)? as usize,
        *body.get(at + 2)?,
    );
    if n == 0 || ss > se || se > LAST_COEFFICIENT {
        return None;
    }
    Some(Scan {
        components,
        ss,
        se,
        ah: a >> 4,
    })
}

/// The example tables of ITU-T T.81 K.3 (what libjpeg writes unless told to optimise): the code
/// counts of each length 1..=16 and the symbols. A Motion-JPEG frame (a webcam's, an AVI's: the
/// AVI1 convention) carries no DHT segment and is decoded with these, by libjpeg and by the
/// decoders here alike; tables 0 (luminance) and 1 (chrominance) start as them.
const STANDARD_DC_COUNTS: [[u8; 16]; 2] = [
    [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
    [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0],
];
const STANDARD_DC_SYMBOLS: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
const STANDARD_AC_COUNTS: [[u8; 16]; 2] = [
    [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 125],
    [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 119],
];
const STANDARD_AC_SYMBOLS: [[u8; 162]; 2] = [
    [
        0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61,
        0x07, 0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xa1, 0x08, 0x23, 0x42, 0xb1, 0xc1, 0x15, 0x52,
        0xd1, 0xf0, 0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0a, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x25,
        0x26, 0x27, 0x28, 0x29, 0x2a, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45,
        0x46, 0x47, 0x48, 0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64,
        0x65, 0x66, 0x67, 0x68, 0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x83,
        0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99,
        0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6,
        0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5, 0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3,
        0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe1, 0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8,
        0xe9, 0xea, 0xf1, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8, 0xf9, 0xfa,
    ],
    [
        0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61,
        0x71, 0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xa1, 0xb1, 0xc1, 0x09, 0x23, 0x33,
        0x52, 0xf0, 0x15, 0x62, 0x72, 0xd1, 0x0a, 0x16, 0x24, 0x34, 0xe1, 0x25, 0xf1, 0x17, 0x18,
        0x19, 0x1a, 0x26, 0x27, 0x28, 0x29, 0x2a, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44,
        0x45, 0x46, 0x47, 0x48, 0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63,
        0x64, 0x65, 0x66, 0x67, 0x68, 0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a,
        0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97,
        0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4,
        0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5, 0xc6, 0xc7, 0xc8, 0xc9, 0xca,
        0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7,
        0xe8, 0xe9, 0xea, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8, 0xf9, 0xfa,
    ],
];

/// The walk's tables and state across the stream's segments.
struct Walk {
    dc: [Option<Huffman>; 4],
    ac: [Option<Huffman>; 4],
    restart_interval: usize,
}

impl Default for Walk {
    /// Tables 0 and 1 as the standard's example tables, until a DHT segment defines them.
    fn default() -> Self {
        let mut walk = Walk {
            dc: Default::default(),
            ac: Default::default(),
            restart_interval: 0,
        };
        for k in 0..2 {
            walk.dc[k] = Huffman::new(&STANDARD_DC_COUNTS[k], &STANDARD_DC_SYMBOLS);
            walk.ac[k] = Huffman::new(&STANDARD_AC_COUNTS[k], &STANDARD_AC_SYMBOLS[k]);
        }
        walk
    }
}

/// Checks that every Huffman-coded scan of `bytes` (a JPEG stream starting with SOI, already
/// walked to its EOI by [`super::jpeg::check_complete`]) codes all of its blocks.
pub(super) fn check_scans(bytes: &[u8]) -> Result<(), Damage> {
    let mut walk = Walk::default();
    let mut frame: Option<Frame> = None;
    let mut scan_number = 0usize;
    for segment in Segments::of(bytes) {
        let Segment { marker, body, .. } = segment?;
        match marker {
            DHT => walk.tables(body).ok_or(Damage::Corrupt {
                scan: scan_number + 1,
                why: "a Huffman table that cannot be one",
            })?,
            DRI => {
                if let [hi, lo, ..] = *body {
                    walk.restart_interval = u16::from_be_bytes([hi, lo]) as usize;
                }
            }
            SOF_BASELINE | SOF_EXTENDED | SOF_PROGRESSIVE => {
                frame = frame_of(marker, body);
                if frame.is_none() {
                    return Ok(()); // the decoder speaks for a header this walk cannot follow
                }
            }
            // Any other frame header (arithmetic, lossless, hierarchical): not this walk's.
            0xc3 | 0xc5..=0xc7 | 0xc9..=0xcb | 0xcd..=0xcf => return Ok(()),
            SOS => {
                scan_number += 1;
                let Some(f) = frame.as_mut() else {
                    return Ok(());
                };
                let Some(scan) = scan_of(body, f) else {
                    return Err(Damage::Corrupt {
                        scan: scan_number,
                        why: "a scan header naming no frame component",
                    });
                };
                // The entropy-coded data starts right after the header.
                let start = body.as_ptr() as usize - bytes.as_ptr() as usize + body.len();
                walk.scan(bytes, start, f, &scan).map_err(|e| match e {
                    ScanError::Premature => Damage::ScanEndsEarly { scan: scan_number },
                    ScanError::Corrupt(why) => Damage::Corrupt {
                        scan: scan_number,
                        why,
                    },
                })?;
            }
            _ => {}
        }
    }
    Ok(())
}

impl Walk {
    /// Reads a DHT segment's tables.
    fn tables(&mut self, mut body: &[u8]) -> Option<()> {
        while !body.is_empty() {
            let tc_th = *body.first()?;
            let counts: [u8; 16] = body.get(1..17)?.try_into().ok()?;
            let n: usize = counts.iter().map(|&c| c as usize).sum();
            let symbols = body.get(17..17 + n)?;
            let table = Huffman::new(&counts, symbols)?;
            let id = (tc_th & 15) as usize;
            match tc_th >> 4 {
                0 => *self.dc.get_mut(id)? = Some(table),
                1 => *self.ac.get_mut(id)? = Some(table),
                _ => return None,
            }
            body = &body[17 + n..];
        }
        Some(())
    }

    fn table(tables: &[Option<Huffman>; 4], id: usize) -> Result<&Huffman, ScanError> {
        tables
            .get(id)
            .and_then(Option::as_ref)
            .ok_or(ScanError::Corrupt(
                "a scan using a Huffman table never defined",
            ))
    }

    /// Walks one scan's entropy-coded data from `start`.
    fn scan(
        &self,
        bytes: &[u8],
        start: usize,
        frame: &mut Frame,
        scan: &Scan,
    ) -> Result<(), ScanError> {
        let mut bits = Bits::new(bytes, start);
        // The scan's MCUs, each a list of (component, block column, block row).
        let interleaved = scan.components.len() > 1;
        let (mcus_w, mcus_h) = if interleaved {
            (frame.mcus_w, frame.mcus_h)
        } else {
            let c = frame.components[scan.components[0].0];
            (c.blocks_w, c.blocks_h)
        };
        let total = mcus_w * mcus_h;
        let mut eobrun = 0u32;
        let mut restarts = 0usize;
        for mcu in 0..total {
            if self.restart_interval > 0 && mcu > 0 && mcu % self.restart_interval == 0 {
                let m = bits.skip_to_marker()?;
                let expected = 0xd0 + (restarts % 8) as u8;
                match bytes.get(m + 1) {
                    Some(&b) if b == expected => {}
                    Some(0xd0..=0xd7) => {
                        return Err(ScanError::Corrupt("a restart marker out of sequence"))
                    }
                    _ => return Err(ScanError::Premature),
                }
                restarts += 1;
                bits.restart(m);
                eobrun = 0;
            }
            let (mx, my) = (mcu % mcus_w, mcu / mcus_w);
            for &(ci, dc_id, ac_id) in &scan.components {
                let c = frame.components[ci];
                let (bw, bh) = if interleaved { (c.h, c.v) } else { (1, 1) };
                for by in 0..bh {
                    for bx in 0..bw {
                        let (col, row) = if interleaved {
                            (mx * c.h + bx, my * c.v + by)
                        } else {
                            (mx, my)
                        };
                        self.block(
                            &mut bits,
                            frame,
                            scan,
                            ci,
                            (col, row),
                            (dc_id, ac_id),
                            &mut eobrun,
                        )?;
                    }
                }
            }
        }
        bits.skip_to_marker()?;
        Ok(())
    }

    /// One block of a scan.
    #[allow(
        clippy::too_many_arguments,
        reason = "a block's place in the scan, its tables and the band's run: each a walk's own"
    )]
    fn block(
        &self,
        bits: &mut Bits<'_>,
        frame: &mut Frame,
        scan: &Scan,
        ci: usize,
        (col, row): (usize, usize),
        (dc_id, ac_id): (usize, usize),
        eobrun: &mut u32,
    ) -> Result<(), ScanError> {
        if !frame.progressive {
            // Sequential: the DC difference, then the AC coefficients to the end of block.
            let s = bits.symbol(Self::table(&self.dc, dc_id)?)?;
            if s > 16 {
                return Err(ScanError::Corrupt("a DC difference of more than 16 bits"));
            }
            bits.take(s as u32)?;
            let ac = Self::table(&self.ac, ac_id)?;
            let mut k = 1usize;
            while k <= LAST_COEFFICIENT {
                // The code and its value bits at once where they fit the lookup.
                let (total, rs) = ac.fast_ac[bits.peek(LOOKUP_BITS) as usize];
                let rs = if total > 0 {
                    bits.skip(total as u32)?;
                    rs
                } else {
                    let rs = bits.symbol(ac)?;
                    bits.take((rs & 15) as u32)?;
                    rs
                };
                let (r, s) = ((rs >> 4) as usize, (rs & 15) as u32);
                if s == 0 {
                    if r != 15 {
                        break;
                    }
                    k += 16;
                } else {
                    k += r;
                    if k > LAST_COEFFICIENT {
                        return Err(ScanError::Corrupt(
                            "a coefficient past the end of its block",
                        ));
                    }
                    k += 1;
                }
            }
            return Ok(());
        }
        if scan.ss == 0 {
            // Progressive DC: first scan a difference, refinement one bit.
            if scan.ah == 0 {
                let s = bits.symbol(Self::table(&self.dc, dc_id)?)?;
                bits.take(s.min(16) as u32)?;
            } else {
                bits.take(1)?;
            }
            return Ok(());
        }
        // Progressive AC: one component, its block (col, row).
        let c = frame.components[ci];
        let Some(history) = frame.nonzero[ci].get_mut(row * c.blocks_w + col) else {
            return Err(ScanError::Corrupt("a block outside its component"));
        };
        let ac = Self::table(&self.ac, ac_id)?;
        if scan.ah == 0 {
            // AC first (T.81 G.1.2.2): runs of zeros, values, end-of-band runs.
            if *eobrun > 0 {
                *eobrun -= 1;
                return Ok(());
            }
            let mut k = scan.ss;
            while k <= scan.se {
                let rs = bits.symbol(ac)?;
                let (r, s) = ((rs >> 4) as u32, (rs & 15) as u32);
                if s == 0 {
                    if r == 15 {
                        k += 16;
                        continue;
                    }
                    *eobrun = (1 << r) + bits.take(r)? - 1;
                    break;
                }
                k += r as usize;
                if k > scan.se {
                    return Err(ScanError::Corrupt("a coefficient past the end of its band"));
                }
                bits.take(s)?;
                *history |= 1 << k;
                k += 1;
            }
            return Ok(());
        }
        // AC refinement (T.81 G.1.2.3): a correction bit for each coefficient already nonzero,
        // new coefficients of magnitude 1 placed among the zero ones.
        let mut k = scan.ss;
        if *eobrun == 0 {
            while k <= scan.se {
                let rs = bits.symbol(ac)?;
                let (mut r, s) = ((rs >> 4) as i32, (rs & 15) as u32);
                if s == 0 && r != 15 {
                    *eobrun = (1 << r) + bits.take(r as u32)?;
                    break;
                }
                if s != 0 {
                    if s != 1 {
                        return Err(ScanError::Corrupt(
                            "a refinement value of more than one bit",
                        ));
                    }
                    bits.take(1)?;
                }
                while k <= scan.se {
                    if *history & (1 << k) != 0 {
                        bits.take(1)?;
                    } else {
                        r -= 1;
                        if r < 0 {
                            break;
                        }
                    }
                    k += 1;
                }
                if s != 0 {
                    if k > scan.se {
                        return Err(ScanError::Corrupt("a coefficient past the end of its band"));
                    }
                    *history |= 1 << k;
                }
                k += 1;
            }
        }
        if *eobrun > 0 {
            while k <= scan.se {
                if *history & (1 << k) != 0 {
                    bits.take(1)?;
                }
                k += 1;
            }
            *eobrun -= 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn asset(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/photos")
            .join(name);
        std::fs::read(path).expect("asset")
    }

    /// The offset just after the last SOS header, where the last scan's data begins, and the
    /// first scan's.
    fn scan_starts(bytes: &[u8]) -> Vec<usize> {
        Segments::of(bytes)
            .filter_map(|s| s.ok())
            .filter(|s| s.marker == SOS)
            .map(|s| s.body.as_ptr() as usize - bytes.as_ptr() as usize + s.body.len())
            .collect()
    }

    /// `bytes` cut at `at` and closed with an EOI marker.
    fn closed_at(bytes: &[u8], at: usize) -> Vec<u8> {
        let mut out = bytes[..at].to_vec();
        out.extend_from_slice(&[0xff, 0xd9]);
        out
    }

    #[test]
    fn whole_streams_pass_and_cut_or_holed_ones_are_named() {
        for name in [
            "building.jpg",
            "building_progressive.jpg",
            "building_restart.jpg",
        ] {
            let whole = asset(name);
            assert_eq!(check_scans(&whole), Ok(()), "{name}");
            let starts = scan_starts(&whole);
            let (first, last) = (starts[0], *starts.last().expect("a scan"));
            // Cut inside the first scan, inside the last, and just before the final EOI's last
            // few bytes of data; each closed with EOI, as "repairs" do.
            for at in [
                first + (starts.get(1).copied().unwrap_or(whole.len()) - first) / 2,
                last + (whole.len() - last) / 2,
                whole.len() - 12,
            ] {
                let cut = closed_at(&whole, at);
                let damage = check_scans(&cut);
                assert!(
                    matches!(
                        damage,
                        Err(Damage::ScanEndsEarly { .. } | Damage::Corrupt { .. })
                    ),
                    "{name} cut at {at} of {}: {damage:?}",
                    whole.len()
                );
            }
            // A lost sector: a fifth of the first scan zeroed.
            let mut holed = whole.clone();
            let span = (starts.get(1).copied().unwrap_or(whole.len()) - first) / 5;
            holed[first + span..first + 2 * span].fill(0);
            assert!(
                check_scans(&holed).is_err(),
                "{name} with a zeroed hole passed"
            );
        }
    }

    #[test]
    fn a_few_extraneous_bytes_pass_and_more_are_a_scan_out_of_step() {
        // Webcams write a byte or two before EOI (libjpeg: "2 extraneous bytes before marker
        // 0xd9"); a stream decoded out of step after a flipped bit can leave as few as 23.
        for name in ["building.jpg", "building_restart.jpg"] {
            let whole = asset(name);
            let eoi = whole.len() - 2;
            for n in [1, MAX_EXTRANEOUS_BYTES, MAX_EXTRANEOUS_BYTES + 1, 23] {
                let mut padded = whole[..eoi].to_vec();
                padded.extend(std::iter::repeat_n(0x55, n));
                padded.extend_from_slice(&whole[eoi..]);
                let checked = check_scans(&padded);
                if n <= MAX_EXTRANEOUS_BYTES {
                    assert_eq!(checked, Ok(()), "{name} with {n} extraneous bytes");
                } else {
                    assert!(
                        matches!(checked, Err(Damage::Corrupt { .. })),
                        "{name} with {n} extraneous bytes: {checked:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn mutated_streams_never_panic() {
        // Bytes flipped, zeroed or cut anywhere: an answer, never a panic (a panic on the walk's
        // thread would refuse a whole file with a worse message).
        let mut rng = crate::synth::Rng::new(16);
        let mut below = |n: u64| rng.next_u64() % n.max(1);
        for name in ["building_progressive.jpg", "building_restart.jpg"] {
            let whole = asset(name);
            for _ in 0..300 {
                let mut bytes = whole.clone();
                for _ in 0..1 + below(8) {
                    let at = below(bytes.len() as u64) as usize;
                    bytes[at] = below(256) as u8;
                }
                if below(4) == 0 {
                    bytes.truncate(below(bytes.len() as u64) as usize);
                }
                let _ = check_scans(&bytes);
            }
        }
    }

    #[test]
    fn a_restart_marker_out_of_sequence_is_corrupt() {
        let mut bytes = asset("building_restart.jpg");
        let start = scan_starts(&bytes)[0];
        let rst = start
            + bytes[start..]
                .windows(2)
                .position(|w| w[0] == 0xff && (0xd0..=0xd7).contains(&w[1]))
                .expect("a restart marker");
        assert_eq!(bytes[rst + 1], 0xd0);
        bytes[rst + 1] = 0xd3;
        assert_eq!(
            check_scans(&bytes),
            Err(Damage::Corrupt {
                scan: 1,
                why: "a restart marker out of sequence"
            })
        );
    }

    #[test]
    fn huffman_tables_decode_every_code_and_refuse_overfull_ones() {
        // Lengths 1, 2, 3 and 10 bits: symbols 7, 8, 9 and (1023 codes' worth of room) 10.
        let mut counts = [0u8; 16];
        counts[0] = 1;
        counts[1] = 1;
        counts[2] = 1;
        counts[9] = 1;
        let t = Huffman::new(&counts, &[7, 8, 9, 10]).expect("table");
        // Codes: 0, 10, 110, 1110000000.
        let data = [0b0101_1011, 0b1000_0000, 0b0011_1111];
        let mut bits = Bits::new(&data, 0);
        let got: Vec<u8> = (0..4)
            .map(|_| bits.symbol(&t).ok().expect("symbol"))
            .collect();
        assert_eq!(got, [7, 8, 9, 10]);
        // Three codes of one bit cannot exist.
        counts = [0; 16];
        counts[0] = 3;
        assert!(Huffman::new(&counts, &[1, 2, 3]).is_none());
    }
}
