//! Binary PGM/PPM (`P5`, `P6`) at 8 or 16 bits read straight into the frame: the header parsed here
//! and the samples read from the file into the frame's buffer in one call, with no buffered copy and
//! no zeroing first (the `image` crate's PNM decoder goes through a `BufReader` and a zeroed
//! buffer: 50-56 ms for a 12 MP RGB8 frame against 6 ms this way from the page cache, the buffer
//! backed by huge pages). Anything else PNM (`P7`, ASCII `P2`/`P3`, other maxvals) is left to the
//! `image` crate, after a pass here that refuses a sample above the maxval (which it would clamp).
//! A file holding a second image after the first (a stream of PGMs) is refused, whoever decodes
//! it.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use super::read::{check_bytes, check_size, ends_early, ReadOptions};
use super::{advise_huge_pages, alloc_error, Image, PixelFormat};
use crate::error::{Error, Result};

/// Bytes of a file's start read first: they serve to sniff its format and hold a PNM header
/// (comments included); a longer header is left to the `image` crate.
pub(super) const HEADER_BYTES: usize = 1024;

/// A `P5`/`P6` header: width, height, pixel type and the offset of the first sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Header {
    width: u32,
    height: u32,
    pixel: PixelFormat,
    data_at: usize,
}

/// Parses a binary PGM/PPM header at the start of `head` (magic, width, height, maxval separated by
/// whitespace and `#` comments, then one whitespace byte); `None` where `head` is not one that this
/// reader takes (another PNM kind, a maxval other than 255 and 65535, a header past `head`).
fn parse_header(head: &[u8]) -> Option<Header> {
    let (color, [width, height, maxval], data_at) = parse_fields(head)?;
    let pixel = match (color, maxval) {
        (false, 255) => PixelFormat::Gray8,
        (true, 255) => PixelFormat::Rgb8,
        (false, 65535) => PixelFormat::Gray16,
        (true, 65535) => PixelFormat::Rgb16,
        _ => return None,
    };
    Some(Header {
        width,
        height,
        pixel,
        data_at,
    })
}

/// A binary PGM/PPM header's fields: whether it is `P6` (colour), width, height and maxval, and
/// the offset of the first sample; `None` where `head` is not such a header.
fn parse_fields(head: &[u8]) -> Option<(bool, [u32; 3], usize)> {
    match head.get(..2)? {
        b"P5" | b"P6" => parse_any_fields(head).map(|(kind, f, at)| (kind == b'6', f, at)),
        _ => None,
    }
}

/// The header fields of a PGM/PPM, binary or plain (`P2`, `P3`, `P5`, `P6`): the magic's digit,
/// width, height and maxval, and the offset of the first sample.
fn parse_any_fields(head: &[u8]) -> Option<(u8, [u32; 3], usize)> {
    let kind = match head.get(..2)? {
        [b'P', k @ (b'2' | b'3' | b'5' | b'6')] => *k,
        _ => return None,
    };
    let mut at = 2usize;
    let mut fields = [0u32; 3];
    for field in &mut fields {
        // Whitespace and comments before each field; at least one whitespace byte or comment.
        let start = at;
        loop {
            match head.get(at)? {
                b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c => at += 1,
                b'#' => {
                    while !matches!(head.get(at)?, b'\n' | b'\r') {
                        at += 1;
                    }
                }
                _ => break,
            }
        }
        if at == start {
            return None;
        }
        let digits = head[at..].iter().take_while(|b| b.is_ascii_digit()).count();
        if digits == 0 || digits > 9 {
            return None;
        }
        *field = std::str::from_utf8(&head[at..at + digits])
            .ok()?
            .parse()
            .ok()?;
        at += digits;
    }
    // Exactly one whitespace byte ends the header.
    if !head.get(at)?.is_ascii_whitespace() {
        return None;
    }
    Some((kind, fields, at + 1))
}

/// How a PNM file's samples are laid out after its header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    /// Samples in the image (pixels times channels).
    samples: u64,
    /// Plain (`P2`, `P3`: decimal numbers) rather than binary.
    plain: bool,
    maxval: u32,
    /// Offset of the first sample.
    data_at: usize,
}

/// The sample layout of a PGM/PPM (`P2`, `P3`, `P5`, `P6`) or PAM (`P7`) whose header is at the
/// start of `head`; `None` where it is none of these (or its header runs past `head`: the decoder
/// names what is wrong).
fn layout(head: &[u8]) -> Option<Layout> {
    if head.starts_with(b"P7") {
        return pam_layout(head);
    }
    let (kind, [w, h, maxval], data_at) = parse_any_fields(head)?;
    let channels = if matches!(kind, b'3' | b'6') { 3 } else { 1 };
    Some(Layout {
        samples: u64::from(w) * u64::from(h) * channels,
        plain: matches!(kind, b'2' | b'3'),
        maxval,
        data_at,
    })
}

/// A PAM header (`P7`, then `WIDTH`, `HEIGHT`, `DEPTH`, `MAXVAL`, `TUPLTYPE` lines and comments,
/// up to `ENDHDR`) as a [`Layout`].
fn pam_layout(head: &[u8]) -> Option<Layout> {
    let end = head.windows(7).position(|w| w == b"ENDHDR\n")? + 7;
    let text = std::str::from_utf8(&head[2..end]).ok()?;
    let (mut w, mut h, mut depth, mut maxval) = (None, None, None, None);
    for line in text.lines().map(str::trim) {
        let mut words = line.split_ascii_whitespace();
        let field = match words.next() {
            Some("WIDTH") => &mut w,
            Some("HEIGHT") => &mut h,
            Some("DEPTH") => &mut depth,
            Some("MAXVAL") => &mut maxval,
            _ => continue,
        };
        *field = Some(words.next()?.parse::<u32>().ok()?);
    }
    Some(Layout {
        samples: u64::from(w?) * u64::from(h?) * u64::from(depth?),
        plain: false,
        maxval: maxval?,
        data_at: end,
    })
}

/// Refuses a PNM file holding another image after its first (`ffmpeg -f image2pipe -c:v pgm`
/// writes such streams): the decoder would read the first and drop the rest. `rest` reads the
/// file from just after the first image's last sample.
fn check_one_image(rest: &mut dyn Read, path: &Path) -> Result<()> {
    let mut after = Vec::with_capacity(PNM_TRAILER_BYTES);
    rest.take(PNM_TRAILER_BYTES as u64)
        .read_to_end(&mut after)
        .map_err(|e| Error::io(path, e))?;
    let next = after.iter().position(|b| !b.is_ascii_whitespace());
    match next.map(|i| &after[i..]) {
        Some([b'P', b'1'..=b'7', sep, ..]) if sep.is_ascii_whitespace() => Err(Error::parse(
            path,
            "holds more than one image (another PNM header follows the first image's samples), \
             and plumbline reads one frame a file: split it first (e.g. `pamsplit`)",
        )),
        _ => Ok(()),
    }
}

/// Bytes after a PNM image's samples looked at for another image's header.
const PNM_TRAILER_BYTES: usize = 64;

/// Refuses a PNM file (`P2`, `P3`, `P5`, `P6`, `P7`) that the `image` crate reads, scaling or
/// parsing its samples, holding a sample above its maxval (the decoder would clamp it silently:
/// the file is damaged or mislabelled), or another image after its first ([`check_one_image`]).
/// Binary samples are checked where the maxval is other than 255 and 65535 (every value fits
/// those), plain ones always. `head` is the file's first bytes and `file` reads it from its start;
/// a file that ends early or holds what is not a sample is left to the decoder to name.
pub(super) fn check_samples_within_maxval(
    head: &[u8],
    file: &mut dyn Read,
    path: &Path,
) -> Result<()> {
    let Some(layout) = layout(head) else {
        return Ok(());
    };
    if layout.maxval == 0 || layout.maxval > 65535 {
        return Ok(()); // refused by the decoder
    }
    let io = |e| Error::io(path, e);
    std::io::copy(&mut file.take(layout.data_at as u64), &mut std::io::sink()).map_err(io)?;
    if layout.plain {
        check_plain_samples(&layout, file, path)
    } else if check_binary_samples(&layout, file, path)? {
        check_one_image(file, path)
    } else {
        Ok(())
    }
}

/// [`check_samples_within_maxval`] of binary samples: whether all of them were there.
fn check_binary_samples(layout: &Layout, data: &mut dyn Read, path: &Path) -> Result<bool> {
    let (maxval, wide) = (layout.maxval, layout.maxval > 255);
    let bytes = layout.samples * if wide { 2 } else { 1 };
    let mut data = data.take(bytes);
    if maxval == 255 || maxval == 65535 {
        let read =
            std::io::copy(&mut data, &mut std::io::sink()).map_err(|e| Error::io(path, e))?;
        return Ok(read == bytes);
    }
    let mut buf = vec![0u8; 1 << 16];
    let mut index = 0u64;
    let mut carry: Option<u8> = None;
    loop {
        let n = data.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if n == 0 {
            return Ok(index == layout.samples);
        }
        let mut bytes = &buf[..n];
        if wide {
            if let Some(hi) = carry.take() {
                let (lo, rest) = (bytes[0], &bytes[1..]);
                check_sample(u32::from(u16::from_be_bytes([hi, lo])), maxval, index, path)?;
                index += 1;
                bytes = rest;
            }
            let pairs = bytes.chunks_exact(2);
            carry = pairs.remainder().first().copied();
            for p in pairs {
                check_sample(
                    u32::from(u16::from_be_bytes([p[0], p[1]])),
                    maxval,
                    index,
                    path,
                )?;
                index += 1;
            }
        } else {
            for &b in bytes {
                check_sample(u32::from(b), maxval, index, path)?;
                index += 1;
            }
        }
    }
}

/// [`check_samples_within_maxval`] of plain samples (decimal numbers between whitespace), and of
/// what follows the last of them.
fn check_plain_samples(layout: &Layout, data: &mut dyn Read, path: &Path) -> Result<()> {
    let mut reader = std::io::BufReader::new(data);
    let (mut index, mut value, mut digits) = (0u64, 0u64, 0u32);
    while index < layout.samples {
        let buf = std::io::BufRead::fill_buf(&mut reader).map_err(|e| Error::io(path, e))?;
        if buf.is_empty() {
            break;
        }
        let mut used = 0;
        for &b in buf {
            used += 1;
            if b.is_ascii_digit() {
                value = (value * 10 + u64::from(b - b'0')).min(u64::from(u32::MAX));
                digits += 1;
            } else if b.is_ascii_whitespace() {
                if digits > 0 {
                    check_sample(value as u32, layout.maxval, index, path)?;
                    index += 1;
                    (value, digits) = (0, 0);
                    if index == layout.samples {
                        break;
                    }
                }
            } else {
                return Ok(()); // not a sample: the decoder's to name
            }
        }
        std::io::BufRead::consume(&mut reader, used);
    }
    if digits > 0 && index < layout.samples {
        check_sample(value as u32, layout.maxval, index, path)?;
        index += 1;
    }
    if index < layout.samples {
        return Ok(()); // ends early: the decoder's to name
    }
    // What the buffer holds past the last sample is the start of the rest of the file.
    let held = std::io::BufRead::fill_buf(&mut reader)
        .map_err(|e| Error::io(path, e))?
        .to_vec();
    check_one_image(&mut held.as_slice().chain(reader.into_inner()), path)
}

fn check_sample(v: u32, maxval: u32, index: u64, path: &Path) -> Result<()> {
    if v > maxval {
        return Err(Error::parse(
            path,
            format!(
                "sample {index} is {v}, above the header's maxval {maxval}: the file is damaged \
                 or its maxval wrong (decoders clamp such samples silently)"
            ),
        ));
    }
    Ok(())
}

/// Reads a binary PGM/PPM file whose first bytes are `head` straight into its frame, checking the
/// header against `options` first; `Ok(None)` where the file is a PNM kind this reader leaves to the
/// `image` crate. A file with fewer samples than its header claims is refused as ending early.
pub(super) fn read(
    file: &mut File,
    head: &[u8],
    path: &Path,
    options: &ReadOptions,
) -> Result<Option<Image>> {
    let Some((header, mut data, len)) = frame_for(head, path, options)? else {
        return Ok(None);
    };
    file.seek(SeekFrom::Start(header.data_at as u64))
        .map_err(|e| Error::io(path, e))?;
    file.take(len as u64)
        .read_to_end(&mut data)
        .map_err(|e| Error::io(path, e))?;
    let img = finish(header, data, len, path)?;
    check_one_image(file, path)?;
    Ok(Some(img))
}

/// [`read`] of a file held in memory.
pub(super) fn decode(bytes: &[u8], path: &Path, options: &ReadOptions) -> Result<Option<Image>> {
    let Some((header, mut data, len)) = frame_for(bytes, path, options)? else {
        return Ok(None);
    };
    let samples = &bytes[header.data_at.min(bytes.len())..];
    data.extend_from_slice(&samples[..len.min(samples.len())]);
    let img = finish(header, data, len, path)?;
    check_one_image(&mut &samples[len.min(samples.len())..], path)?;
    Ok(Some(img))
}

/// The header at the start of `head` (see [`parse_header`]) checked against `options`, with an
/// empty buffer that can hold the frame's `len` bytes.
fn frame_for(
    head: &[u8],
    path: &Path,
    options: &ReadOptions,
) -> Result<Option<(Header, Vec<u8>, usize)>> {
    let Some(header) = parse_header(head) else {
        return Ok(None);
    };
    let (w, h, pixel) = (header.width, header.height, header.pixel);
    check_size(path, w, h, options, || None)?;
    let bytes = check_bytes(path, w, h, pixel)?;
    let what = || format!("its {w}x{h} {} pixels", pixel.name());
    let context = path.display().to_string();
    let len = usize::try_from(bytes).map_err(|_| alloc_error(&context, bytes, what()))?;
    let mut data = Vec::new();
    data.try_reserve_exact(len)
        .map_err(|_| alloc_error(&context, bytes, what()))?;
    // The read fills the whole buffer: huge pages spare it thousands of page faults.
    advise_huge_pages(data.as_mut_ptr(), data.capacity());
    Ok(Some((header, data, len)))
}

/// The frame from its samples as read: refused as ending early when fewer than `len` bytes came.
fn finish(header: Header, mut data: Vec<u8>, len: usize, path: &Path) -> Result<Image> {
    if data.len() < len {
        return Err(ends_early(path, image::ImageFormat::Pnm));
    }
    if header.pixel.bytes_per_channel() == 2 && cfg!(target_endian = "little") {
        // PNM samples are big-endian; ours little-endian.
        for s in data.chunks_exact_mut(2) {
            s.swap(0, 1);
        }
    }
    Image::from_raw(header.width, header.height, header.pixel, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_with_comments_and_each_depth_parse() {
        let h = parse_header(b"P6\n# made by hand\n4090 3072\n255\nxyz").expect("P6");
        assert_eq!(
            (h.width, h.height, h.pixel, h.data_at),
            (4090, 3072, PixelFormat::Rgb8, 32)
        );
        let h = parse_header(b"P5 7\t5 # c\n65535 ").expect("P5");
        assert_eq!((h.width, h.height, h.pixel), (7, 5, PixelFormat::Gray16));
        assert_eq!(h.data_at, 17);
    }

    #[test]
    fn frames_read_here_equal_the_image_crates_and_short_ones_are_refused() {
        let options = ReadOptions::default();
        let mut file = b"P6\n# camera 3\n5 3\n255\n".to_vec();
        file.extend((0..45u8).map(|v| v.wrapping_mul(37)));
        let ours = decode(&file, Path::new("f.ppm"), &options)
            .expect("decode")
            .expect("taken");
        let theirs = image::load_from_memory(&file)
            .expect("image crate")
            .to_rgb8();
        assert_eq!(ours.data, theirs.into_raw());
        let mut wide = b"P5 2 2 65535\n".to_vec();
        wide.extend([0x12, 0x34, 0, 1, 0xff, 0, 0, 0]);
        let ours = decode(&wide, Path::new("f.pgm"), &options)
            .expect("decode")
            .expect("taken");
        assert_eq!(ours.format, PixelFormat::Gray16);
        assert_eq!(ours.data, [0x34, 0x12, 1, 0, 0, 0xff, 0, 0]);
        let e = decode(&file[..file.len() - 1], Path::new("f.ppm"), &options).expect_err("short");
        assert!(
            e.to_string().contains("f.ppm") && e.to_string().contains("ends early"),
            "{e}"
        );
        let e = decode(b"P6\n70000 2\n255\n", Path::new("big.ppm"), &options).expect_err("side");
        assert!(e.to_string().contains("70000x2"), "{e}");
    }

    #[test]
    fn other_pnm_kinds_are_left_to_the_image_crate() {
        for head in [
            &b"P3\n2 2\n255\n"[..],
            b"P7\nWIDTH 2\n",
            b"P6\n2 2\n1023\n",
            b"P6\n2 2\n255",
            b"P62 2\n255\n",
            b"P6\n2 2\n255x",
            b"P6\n1234567890 2\n255\n",
        ] {
            assert_eq!(
                parse_header(head),
                None,
                "{:?}",
                String::from_utf8_lossy(head)
            );
        }
    }
}
