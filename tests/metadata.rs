//! What a still output carries over from its input: the ICC colour profile and the EXIF block, the
//! EXIF made true of the output (its size, no thumbnail, and orientation 1 where the frame was
//! levelled), through `correct` (one frame and a folder) and `warp`, into JPEG, PNG and TIFF; none
//! with `--strip-metadata`, none into PNM. The input is written by the `image` crate's own JPEG
//! encoder and the outputs read back by its decoders, not by plumbline's metadata code.

use std::io::Cursor;
use std::path::Path;

use image::codecs::jpeg::{JpegDecoder, JpegEncoder};
use image::codecs::png::PngDecoder;
use image::codecs::tiff::TiffDecoder;
use image::{ExtendedColorType, ImageDecoder, ImageEncoder};
use plumbline::image::{read_image, PixelFormat};

use crate::util::{plumbline, png_chunk, Cmd, TempDir};

/// An RGB profile of `len` bytes: a header with the `RGB ` colour space and the `acsp` signature,
/// the rest filler. Over 65519 bytes, a JPEG holds it in two APP2 chunks.
fn profile(len: usize) -> Vec<u8> {
    let mut p: Vec<u8> = (0..len).map(|i| (i * 13 % 253) as u8).collect();
    p[..4].copy_from_slice(&(len as u32).to_be_bytes());
    p[16..20].copy_from_slice(b"RGB ");
    p[36..40].copy_from_slice(b"acsp");
    p
}

/// An EXIF block as cameras write it, big-endian: IFD0 with Make "ACME", Orientation 6 and the
/// Exif pointer, linked to IFD1 (a thumbnail's directory); the Exif directory with
/// PixelXDimension and PixelYDimension (LONG) of the input's size.
fn camera_exif(w: u32, h: u32) -> Vec<u8> {
    let mut e = b"MM\0*".to_vec();
    e.extend_from_slice(&8u32.to_be_bytes());
    let entry = |e: &mut Vec<u8>, tag: u16, kind: u16, count: u32, value: [u8; 4]| {
        e.extend_from_slice(&tag.to_be_bytes());
        e.extend_from_slice(&kind.to_be_bytes());
        e.extend_from_slice(&count.to_be_bytes());
        e.extend_from_slice(&value);
    };
    // IFD0 at 8: three entries (8 + 2 + 36 + 4 = 50), the Exif directory at 50 (two entries, to
    // 80), IFD1 at 80 (one entry, to 98), then "ACME\0" at 98.
    e.extend_from_slice(&3u16.to_be_bytes());
    entry(&mut e, 0x010f, 2, 5, 98u32.to_be_bytes());
    entry(&mut e, 0x0112, 3, 1, [0, 6, 0, 0]);
    entry(&mut e, 0x8769, 4, 1, 50u32.to_be_bytes());
    e.extend_from_slice(&80u32.to_be_bytes());
    e.extend_from_slice(&2u16.to_be_bytes());
    entry(&mut e, 0xa002, 4, 1, w.to_be_bytes());
    entry(&mut e, 0xa003, 4, 1, h.to_be_bytes());
    e.extend_from_slice(&0u32.to_be_bytes());
    e.extend_from_slice(&1u16.to_be_bytes());
    entry(&mut e, 0x0103, 3, 1, [0, 6, 0, 0]);
    e.extend_from_slice(&0u32.to_be_bytes());
    e.extend_from_slice(b"ACME\0");
    e
}

/// The SHORT or LONG value of `tag` in the directory at `at` of the EXIF block `e` (in the byte
/// order its header names), and the directory's link to the next one.
fn exif_value(e: &[u8], at: usize, tag: u16) -> (Option<u32>, u32) {
    let (value, link) = exif_entry(e, at, tag);
    (value.map(|(_, v)| v), link)
}

/// The count and SHORT or LONG value (the offset, for a longer value) of `tag` in the directory
/// at `at` of the block `e`, and the directory's link.
fn exif_entry(e: &[u8], at: usize, tag: u16) -> (Option<(u32, u32)>, u32) {
    let big = e.starts_with(b"MM");
    let u16_at = |i: usize| {
        let b = [e[i], e[i + 1]];
        if big {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    let u32_at = |i: usize| {
        let b: [u8; 4] = e[i..i + 4].try_into().expect("4 bytes");
        if big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        }
    };
    let n = u16_at(at) as usize;
    let value = (0..n)
        .map(|i| at + 2 + 12 * i)
        .find(|&x| u16_at(x) == tag)
        .map(|x| {
            let v = match u16_at(x + 2) {
                3 => u32::from(u16_at(x + 8)),
                _ => u32_at(x + 8),
            };
            (u32_at(x + 4), v)
        });
    (value, u32_at(at + 2 + 12 * n))
}

/// The make (IFD0's ASCII `Make`) an EXIF block names.
fn exif_make(e: &[u8]) -> Option<String> {
    let at = {
        let b: [u8; 4] = e[4..8].try_into().expect("4 bytes");
        if e.starts_with(b"MM") {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        }
    } as usize;
    let (count, offset) = exif_entry(e, at, 0x010f).0?;
    let bytes = e.get(offset as usize..(offset + count) as usize)?;
    Some(
        String::from_utf8_lossy(bytes)
            .trim_end_matches('\0')
            .to_string(),
    )
}

/// A TIFF output's make (IFD0's `Make`) and whether it has an Exif directory, read by the `tiff`
/// crate.
fn tiff_make_and_exif(path: &Path) -> (Option<String>, bool) {
    use tiff::tags::Tag;
    let bytes = std::fs::read(path).expect("tiff");
    let mut d = tiff::decoder::Decoder::new(Cursor::new(bytes)).expect("tiff");
    let make = d
        .find_tag(Tag::Make)
        .expect("make")
        .map(|v| v.into_string().expect("ASCII"));
    let exif = d.find_tag(Tag::ExifDirectory).expect("exif").is_some();
    (make, exif)
}

/// The output's profile and EXIF block, read by the `image` crate's decoder of its format.
fn carried(path: &Path) -> (Option<Vec<u8>>, Option<Vec<u8>>) {
    let bytes = std::fs::read(path).expect("output");
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    match ext {
        "jpg" => {
            let mut d = JpegDecoder::new(Cursor::new(&bytes)).expect("jpeg");
            (
                d.icc_profile().expect("icc"),
                d.exif_metadata().expect("exif"),
            )
        }
        "png" => {
            let mut d = PngDecoder::new(Cursor::new(&bytes)).expect("png");
            (
                d.icc_profile().expect("icc"),
                d.exif_metadata().expect("exif"),
            )
        }
        "tif" => {
            let mut d = TiffDecoder::new(Cursor::new(&bytes)).expect("tiff");
            (d.icc_profile().expect("icc"), None)
        }
        _ => panic!("no reader for {}", path.display()),
    }
}

/// Checks that `path` carries `icc` and the camera's EXIF made true of the file's size, with
/// orientation `orientation`.
fn check_carried(path: &Path, icc: &[u8], orientation: u32) {
    let img = read_image(path).expect("output reads");
    let (got_icc, exif) = carried(path);
    // (Compared without printing 70 kB on a failure.)
    assert!(
        got_icc.as_deref() == Some(icc),
        "{}: profile",
        path.display()
    );
    let ext = path.extension().and_then(|e| e.to_str());
    if ext == Some("tif") {
        // The make moves into the TIFF's own directory; the Exif directory held only the
        // pixel dimensions, which EXIF allows in compressed files only, so there is none.
        assert_eq!(
            tiff_make_and_exif(path),
            (Some("ACME".to_string()), false),
            "{}: the make, no Exif directory",
            path.display()
        );
        return;
    }
    let e = exif.unwrap_or_else(|| panic!("{}: no EXIF", path.display()));
    assert_eq!(&e[98..103], b"ACME\0", "{}: the make", path.display());
    let (o, link) = exif_value(&e, 8, 0x0112);
    assert_eq!(o, Some(orientation), "{}: orientation", path.display());
    assert_eq!(link, 0, "{}: the thumbnail is unlinked", path.display());
    let sub = exif_value(&e, 8, 0x8769).0.expect("exif pointer") as usize;
    assert_eq!(
        (exif_value(&e, sub, 0xa002).0, exif_value(&e, sub, 0xa003).0),
        (Some(img.width), Some(img.height)),
        "{}: pixel dimensions",
        path.display()
    );
}

#[test]
fn still_outputs_keep_their_inputs_colour_profile_and_exif_made_true_of_them() {
    let dir = TempDir::new("metadata");
    let (w, h) = (96u32, 72u32);
    let pixels: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 256) as u8).collect();
    let icc = profile(70_000);
    let mut input = Vec::new();
    let mut encoder = JpegEncoder::new_with_quality(&mut input, 90);
    encoder.set_icc_profile(icc.clone()).expect("icc");
    encoder.set_exif_metadata(camera_exif(w, h)).expect("exif");
    encoder
        .write_image(&pixels, w, h, ExtendedColorType::Rgb8)
        .expect("encode");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("folder");
    let src = frames.join("view.jpg");
    std::fs::write(&src, &input).expect("input");
    assert_eq!(read_image(&src).expect("input").format, PixelFormat::Rgb8);
    let camera = dir.write(
        "camera.json",
        &format!(
            r#"{{"width": {w}, "height": {h}, "fx": 90, "fy": 90, "cx": 48, "cy": 36,
               "distortion": {{"model": "division", "lambda": -0.1}}}}"#
        ),
    );
    let calib = dir.write(
        "calib.json",
        r#"{"R_ic": [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}"#,
    );
    // Levelled (the canvas grown by --fit): the profile and EXIF kept, orientation 1.
    for out in ["out.jpg", "out.png", "out.tif"] {
        Cmd::correct(dir.path(), "cpu", &camera, &calib, "3,-2")
            .arg("--fit")
            .io(&src, dir.join(out))
            .ok();
        check_carried(&dir.join(out), &icc, 1);
    }
    assert_ne!(read_image(&dir.join("out.png")).expect("out").width, w);
    // A folder of frames, the same.
    let csv = dir.write("r.csv", "image,theta,phi\nview.jpg,3,-2\n");
    plumbline(dir.path())
        .arg("correct")
        .flag("--backend", "cpu")
        .flag("--camera", &camera)
        .flag("--calib", &calib)
        .flag("--readings", &csv)
        .io(&frames, dir.join("levelled"))
        .ok();
    check_carried(&dir.join("levelled/view.jpg"), &icc, 1);
    // `warp` applies a homography of the caller's own: the orientation stays the input's.
    let shift = dir.write("h.json", r#"{"H": [[1, 0, 4], [0, 1, -3], [0, 0, 1]]}"#);
    Cmd::warp(dir.path(), "cpu", &shift)
        .io(&src, dir.join("warped.jpg"))
        .flag("--size", "80x60")
        .ok();
    check_carried(&dir.join("warped.jpg"), &icc, 6);
    // A TIFF holds the orientation as its own tag: written there, read back from there into a
    // JPEG's or PNG's EXIF (both were dropped), and set to the default (no tag) when levelled.
    let orientation = |path: &Path| {
        if path.extension().is_some_and(|e| e == "tif") {
            let bytes = std::fs::read(path).expect("tiff");
            let mut d = TiffDecoder::new(Cursor::new(&bytes)).expect("tiff");
            let o = u32::from(d.orientation().expect("orientation").to_exif());
            return (o != 1).then_some(o);
        }
        let e = carried(path).1?;
        image::metadata::Orientation::from_exif_chunk(&e).map(|o| u32::from(o.to_exif()))
    };
    Cmd::warp(dir.path(), "cpu", &shift)
        .io(&src, dir.join("warped.tif"))
        .ok();
    assert_eq!(orientation(&dir.join("warped.tif")), Some(6));
    for out in ["from_tif.png", "from_tif.jpg", "from_tif.tif"] {
        Cmd::warp(dir.path(), "cpu", &shift)
            .io(dir.join("warped.tif"), dir.join(out))
            .ok();
        assert_eq!(orientation(&dir.join(out)), Some(6), "{out}");
    }
    // ...and the make with it, from the TIFF's directory into a JPEG's or PNG's EXIF block.
    for out in ["from_tif.png", "from_tif.jpg"] {
        let e = carried(&dir.join(out)).1.expect("EXIF");
        assert_eq!(exif_make(&e).as_deref(), Some("ACME"), "{out}");
    }
    assert_eq!(
        tiff_make_and_exif(&dir.join("from_tif.tif")).0.as_deref(),
        Some("ACME")
    );
    Cmd::correct(dir.path(), "cpu", &camera, &calib, "3,-2")
        .io(dir.join("warped.tif"), dir.join("levelled.tif"))
        .ok();
    assert_eq!(orientation(&dir.join("levelled.tif")), None);
    // PNM has no place for either; --strip-metadata writes the pixels only.
    Cmd::correct(dir.path(), "cpu", &camera, &calib, "3,-2")
        .io(&src, dir.join("out.ppm"))
        .ok();
    for out in ["bare.jpg", "bare.png", "bare.tif"] {
        Cmd::correct(dir.path(), "cpu", &camera, &calib, "3,-2")
            .arg("--strip-metadata")
            .io(&src, dir.join(out))
            .ok();
        assert_eq!(carried(&dir.join(out)), (None, None), "{out}");
    }
    Cmd::warp(dir.path(), "cpu", &shift)
        .arg("--strip-metadata")
        .io(&src, dir.join("bare_warp.png"))
        .ok();
    assert_eq!(carried(&dir.join("bare_warp.png")), (None, None));
    // A PNG with its eXIf after the image data, as ImageMagick writes it, gives its EXIF too.
    let png = std::fs::read(dir.join("bare.png")).expect("png");
    let iend = png.len() - 12;
    let mut late = png[..iend].to_vec();
    late.extend(png_chunk(b"eXIf", &camera_exif(w, h)));
    late.extend_from_slice(&png[iend..]);
    let late_src = dir.join("late.png");
    std::fs::write(&late_src, &late).expect("png");
    let as_jpeg = dir.join("late_out.jpg");
    Cmd::warp(dir.path(), "cpu", &shift)
        .io(&late_src, &as_jpeg)
        .ok();
    let exif = carried(&as_jpeg).1.expect("the EXIF carried");
    assert_eq!(exif_value(&exif, 8, 0x0112).0, Some(6));
    assert_eq!(&exif[98..103], b"ACME\0");
}

#[test]
fn metadata_that_does_not_hold_together_is_left_out_and_the_frame_still_written() {
    let dir = TempDir::new("metadata-bad");
    let (w, h) = (64u32, 48u32);
    let pixels = vec![128u8; (w * h) as usize];
    // An EXIF block whose IFD0 lies beyond its end, and an RGB profile on gray pixels.
    let mut exif = camera_exif(w, h);
    exif[4..8].copy_from_slice(&5000u32.to_be_bytes());
    let mut input = Vec::new();
    let mut encoder = JpegEncoder::new_with_quality(&mut input, 90);
    encoder.set_icc_profile(profile(300)).expect("icc");
    encoder.set_exif_metadata(exif).expect("exif");
    encoder
        .write_image(&pixels, w, h, ExtendedColorType::L8)
        .expect("encode");
    let src = dir.join("gray.jpg");
    std::fs::write(&src, &input).expect("input");
    let identity = dir.write("h.json", r#"{"H": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}"#);
    for out in ["out.jpg", "out.png"] {
        Cmd::warp(dir.path(), "cpu", &identity)
            .io(&src, dir.join(out))
            .ok();
        assert_eq!(carried(&dir.join(out)), (None, None), "{out}");
        assert_eq!(read_image(&dir.join(out)).expect("out").width, w);
    }
}

/// A 70 kB EXIF block, little-endian: IFD0 with Make "ACME" and the Exif and GPS pointers, the
/// Exif directory with ISO 400 and a 70000-byte UserComment at the end, the GPS directory with
/// GPSVersionID 2.3.0.0.
fn long_exif() -> Vec<u8> {
    let mut e = b"II*\0".to_vec();
    e.extend_from_slice(&8u32.to_le_bytes());
    let entry = |e: &mut Vec<u8>, tag: u16, kind: u16, count: u32, value: [u8; 4]| {
        e.extend_from_slice(&tag.to_le_bytes());
        e.extend_from_slice(&kind.to_le_bytes());
        e.extend_from_slice(&count.to_le_bytes());
        e.extend_from_slice(&value);
    };
    // IFD0 at 8 (to 50), Exif at 50 (to 80), GPS at 80 (to 98), "ACME" at 98, the comment at 104.
    e.extend_from_slice(&3u16.to_le_bytes());
    entry(&mut e, 0x010f, 2, 5, 98u32.to_le_bytes());
    entry(&mut e, 0x8769, 4, 1, 50u32.to_le_bytes());
    entry(&mut e, 0x8825, 4, 1, 80u32.to_le_bytes());
    e.extend_from_slice(&0u32.to_le_bytes());
    e.extend_from_slice(&2u16.to_le_bytes());
    entry(&mut e, 0x8827, 3, 1, [0x90, 0x01, 0, 0]);
    entry(&mut e, 0x9286, 7, 70_000, 104u32.to_le_bytes());
    e.extend_from_slice(&0u32.to_le_bytes());
    e.extend_from_slice(&1u16.to_le_bytes());
    entry(&mut e, 0x0000, 1, 4, [2, 3, 0, 0]);
    e.extend_from_slice(&0u32.to_le_bytes());
    e.extend_from_slice(b"ACME\0\0");
    e.extend(std::iter::repeat_n(b'a', 70_000));
    e
}

#[test]
fn an_exif_block_split_over_jpeg_segments_is_joined_or_written_anew_never_pointing_outside() {
    let dir = TempDir::new("metadata-split");
    let (w, h) = (64u32, 48u32);
    let pixels: Vec<u8> = (0..w * h * 3).map(|i| (i * 5 % 256) as u8).collect();
    let mut plain = Vec::new();
    JpegEncoder::new_with_quality(&mut plain, 90)
        .write_image(&pixels, w, h, ExtendedColorType::Rgb8)
        .expect("encode");
    let exif = long_exif();
    // exiftool's multi-segment EXIF: full APP1 segments, the later ones without a TIFF header.
    let first = 65533 - 6;
    let with_segments = |parts: &[&[u8]]| {
        let mut j = plain[..2].to_vec();
        for p in parts {
            j.extend_from_slice(&[0xff, 0xe1]);
            j.extend_from_slice(&((p.len() + 8) as u16).to_be_bytes());
            j.extend_from_slice(b"Exif\0\0");
            j.extend_from_slice(p);
        }
        j.extend_from_slice(&plain[2..]);
        j
    };
    let identity = dir.write("h.json", r#"{"H": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}"#);
    // The make, the GPS directory and the comment (where it is carried) lie inside the block;
    // whether the Exif directory holds the comment.
    let check = |e: &[u8], what: &str| -> bool {
        let b: [u8; 4] = e[4..8].try_into().expect("4 bytes");
        let ifd0 = if e.starts_with(b"MM") {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        } as usize;
        let (gps, _) = exif_value(e, ifd0, 0x8825);
        let sub = exif_value(e, ifd0, 0x8769).0.expect("exif pointer") as usize;
        let comment = exif_entry(e, sub, 0x9286).0;
        if let Some((count, at)) = comment {
            assert!(
                (at + count) as usize <= e.len(),
                "{what}: the comment runs past the block"
            );
        }
        assert_eq!(exif_make(e).as_deref(), Some("ACME"), "{what}: the make");
        let gps = gps.expect("gps pointer") as usize;
        assert!(
            gps + 18 <= e.len(),
            "{what}: the GPS directory lies outside"
        );
        assert_eq!(
            exif_value(e, gps, 0x0000).0,
            Some(0x0302),
            "{what}: GPSVersionID"
        );
        comment.is_some()
    };
    for (name, input) in [
        ("joined", with_segments(&[&exif[..first], &exif[first..]])),
        ("first segment only", with_segments(&[&exif[..first]])),
    ] {
        let src = dir.join("split.jpg");
        std::fs::write(&src, &input).expect("input");
        for out in ["out.png", "out.jpg"] {
            let path = dir.join(out);
            Cmd::warp(dir.path(), "cpu", &identity).io(&src, &path).ok();
            let e = carried(&path)
                .1
                .unwrap_or_else(|| panic!("{name} {out}: no EXIF"));
            let comment = check(&e, &format!("{name} {out}"));
            // The comment goes only where it was whole and the output has room (PNG's eXIf; a
            // JPEG segment holds 64 kB).
            assert_eq!(
                comment,
                name == "joined" && out == "out.png",
                "{name} {out}: comment"
            );
            std::fs::remove_file(&path).expect("rm");
        }
    }
}
