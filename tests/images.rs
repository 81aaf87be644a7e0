//! Image files that users give: damaged, truncated, hostile (decompression bombs) or not files at all
//! are refused with one line naming the file, quickly and before allocating; frames that cannot be
//! allocated are errors, not aborts; PNM outputs are the plain binary `P5`/`P6` that other tools open.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use plumbline::image::{
    decode_image, encode_image, read_image, read_image_with, write_image, Image, PixelFormat,
    ReadOptions, DEFAULT_MAX_MEGAPIXELS,
};
use plumbline::synth::Rng;

use crate::util::{assert_clean_failure, png_chunk, Cmd, TempDir};

/// A noisy frame with smooth shading, so compressed formats have real scan data to cut.
fn frame(width: u32, height: u32, format: PixelFormat, seed: u64) -> Image {
    let mut rng = Rng::new(seed);
    let mut img = Image::new(width, height, format);
    let (c, b) = (
        format.channels() as usize,
        format.bytes_per_channel() as usize,
    );
    let max = format.max_value() as f64;
    for y in 0..height as usize {
        for x in 0..width as usize {
            for k in 0..c {
                let shade = (x + 2 * y + 37 * k) as f64 / (width + 2 * height) as f64;
                let v = ((0.7 * shade + 0.3 * rng.uniform()) * max).round() as u32;
                let off = ((y * width as usize + x) * c + k) * b;
                if b == 1 {
                    img.data[off] = v as u8;
                } else {
                    img.data[off..off + 2].copy_from_slice(&(v as u16).to_le_bytes());
                }
            }
        }
    }
    img
}

/// The error reading `path` gives, as text; a read that succeeds fails the test (naming the size).
fn read_error(path: &Path) -> String {
    match read_image(path) {
        Ok(img) => panic!(
            "{} accepted as {}x{} {}",
            path.display(),
            img.width,
            img.height,
            img.format.name()
        ),
        Err(e) => e.to_string(),
    }
}

/// The identity homography file `warp` needs.
fn identity(dir: &TempDir) -> PathBuf {
    dir.write("h.json", r#"{"H": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}"#)
}

/// The offsets of a JPEG stream's marker segments after SOI, as `(marker, offset of its FF)`, up to
/// the first scan (SOS included).
fn jpeg_segments(bytes: &[u8]) -> Vec<(u8, usize)> {
    let mut out = Vec::new();
    let mut i = 2;
    while i + 4 <= bytes.len() {
        assert_eq!(bytes[i], 0xff, "marker expected at {i}");
        let marker = bytes[i + 1];
        out.push((marker, i));
        if marker == 0xda {
            break;
        }
        i += 2 + u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]) as usize;
    }
    out
}

/// A JPEG of `img` (baseline, as the `image` crate encodes).
fn jpeg(img: &Image) -> Vec<u8> {
    encode_image(img, Path::new("x.jpg")).expect("encode jpeg")
}

/// The same JPEG with its SOF0 header patched to claim `w x h` pixels.
fn jpeg_claiming(bytes: &[u8], w: u16, h: u16) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let (_, sof) = *jpeg_segments(bytes)
        .iter()
        .find(|(m, _)| *m == 0xc0)
        .expect("SOF0");
    out[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    out[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    out
}

/// `main` with an EXIF-style APP1 segment holding a whole JPEG thumbnail (with its own EOI) put
/// right after SOI, as cameras write them.
fn with_thumbnail(main: &[u8], thumbnail: &[u8]) -> Vec<u8> {
    with_exif(main, thumbnail)
}

/// An EXIF block as cameras write it (a little-endian TIFF header and one IFD) holding only the
/// orientation tag (0x0112, one SHORT) with value `tag`.
fn exif_orientation(tag: u16) -> Vec<u8> {
    let mut tiff = b"II*\0".to_vec();
    tiff.extend_from_slice(&8u32.to_le_bytes());
    tiff.extend_from_slice(&1u16.to_le_bytes());
    tiff.extend_from_slice(&0x0112u16.to_le_bytes());
    tiff.extend_from_slice(&3u16.to_le_bytes());
    tiff.extend_from_slice(&1u32.to_le_bytes());
    tiff.extend_from_slice(&tag.to_le_bytes());
    tiff.extend_from_slice(&[0, 0]);
    tiff.extend_from_slice(&0u32.to_le_bytes());
    tiff
}

/// `main` with an APP1 segment `Exif\0\0` + `body` put right after SOI.
fn with_exif(main: &[u8], body: &[u8]) -> Vec<u8> {
    let mut app1 = b"Exif\0\0".to_vec();
    app1.extend_from_slice(body);
    let mut out = main[..2].to_vec();
    out.extend_from_slice(&[0xff, 0xe1]);
    out.extend_from_slice(&((app1.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&app1);
    out.extend_from_slice(&main[2..]);
    out
}

/// A whole PNG file (IHDR, a small IDAT, IEND) whose header claims `w x h` gray8 pixels.
fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    // zlib: one stored block of 64 zero bytes (its Adler-32 is 0x00400001).
    let mut idat = vec![0x78, 0x01, 0x01, 64, 0, !64, 0xff];
    idat.extend_from_slice(&[0; 64]);
    idat.extend_from_slice(&[0x00, 0x40, 0x00, 0x01]);
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    out.extend(png_chunk(b"IHDR", &ihdr));
    out.extend(png_chunk(b"IDAT", &idat));
    out.extend(png_chunk(b"IEND", &[]));
    out
}

#[test]
fn a_jpeg_with_a_scan_per_component_decodes_as_its_interleaved_twin() {
    // Baseline JPEGs whose components come in separate scans (jpegtran -scans, lossless), with
    // vertical chroma subsampling: zune-jpeg 0.5.15 decoded them into green stripes (tests/data/jpeg).
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/jpeg");
    let pairs: [(&str, &[&str]); 2] = [
        (
            "interleaved-420.jpg",
            &["scan-per-component-420.jpg", "luma-then-chroma-420.jpg"],
        ),
        ("interleaved-440.jpg", &["scan-per-component-440.jpg"]),
    ];
    for (twin, layouts) in pairs {
        let expected = read_image(&data.join(twin)).expect(twin);
        assert_eq!(
            (expected.width, expected.height, expected.format),
            (160, 120, PixelFormat::Rgb8)
        );
        for name in layouts {
            let got = read_image(&data.join(name)).expect(name);
            assert!(
                got.data == expected.data,
                "{name} decodes differently from {twin}"
            );
        }
    }
}

#[test]
fn a_motion_jpeg_frame_without_huffman_tables_decodes_with_the_standards() {
    // A webcam's MJPEG frame saved as it comes carries no DHT segment (the AVI1 convention): its
    // scans use the example tables of T.81 K.3, which libjpeg (cjpeg) writes when not optimising.
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/jpeg");
    let whole = std::fs::read(data.join("interleaved-440.jpg")).expect("fixture");
    let segments = jpeg_segments(&whole);
    let mut bare = whole[..2].to_vec();
    for (k, &(marker, at)) in segments.iter().enumerate() {
        let end = segments.get(k + 1).map_or(whole.len(), |&(_, next)| next);
        if marker != 0xc4 {
            bare.extend_from_slice(&whole[at..end]);
        }
    }
    assert!(bare.len() < whole.len(), "the fixture had its tables");
    let dir = TempDir::new("mjpeg");
    let path = dir.join("webcam.jpg");
    std::fs::write(&path, &bare).expect("write");
    let expected = read_image(&data.join("interleaved-440.jpg")).expect("whole");
    let got = read_image(&path).expect("a frame with the standard tables");
    assert!(got.data == expected.data, "decoded differently");
}

#[test]
fn a_truncated_jpeg_is_refused() {
    let dir = TempDir::new("jpegcut");
    let h = identity(&dir);
    for format in [PixelFormat::Gray8, PixelFormat::Rgb8] {
        let whole = jpeg(&frame(96, 64, format, 1));
        let sos = jpeg_segments(&whole).last().expect("SOS").1;
        // Cut inside the headers (the decoder's own words were given: "I/O errors Not enough
        // bytes"), inside the scan, just after the scan header, and only the EOI marker lost.
        for cut in [
            sos / 2,
            sos - 4,
            whole.len() / 2,
            sos + 20,
            whole.len() - 2,
            whole.len() - 1,
        ] {
            let path = dir.join("view01.jpg");
            std::fs::write(&path, &whole[..cut]).expect("write");
            let e = read_error(&path);
            assert!(
                e.contains("view01.jpg") && e.contains("ends early"),
                "cut at {cut}/{}: {e}",
                whole.len()
            );
            let out = dir.join("out.png");
            Cmd::warp(dir.path(), "cpu", &h)
                .io(&path, &out)
                .fails(&["view01.jpg", "ends early"]);
            assert!(!out.exists(), "an output was written from a truncated JPEG");
        }
        // The whole file still reads, through the library and the tool.
        let path = dir.join("whole.jpg");
        std::fs::write(&path, &whole).expect("write");
        assert_eq!(read_image(&path).expect("whole JPEG").format, format);
        Cmd::warp(dir.path(), "cpu", &h)
            .io(&path, dir.join("whole_out.png"))
            .ok();
    }
}

#[test]
fn a_jpeg_cut_between_two_scans_and_closed_with_an_end_marker_is_refused() {
    // Whole scans only: the entropy walk finds nothing wrong, and the decoders make a blocky frame
    // of a progressive file's first scans, a gray one of a colour file coded a component a scan.
    let dir = TempDir::new("jpegscans");
    let h = identity(&dir);
    let photos = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/photos");
    for name in ["building_progressive.jpg", "building_scans.jpg"] {
        let whole = std::fs::read(photos.join(name)).expect("asset");
        // Every SOS marker after the first: the stream cut just before it holds whole scans.
        let mut cuts = Vec::new();
        let mut i = 2;
        while i + 1 < whole.len() {
            if whole[i] == 0xff && whole[i + 1] == 0xda {
                cuts.push(i);
            }
            i += 1;
        }
        assert!(cuts.len() >= 3, "{name}: {} scans", cuts.len());
        for &cut in &cuts[1..] {
            let mut closed = whole[..cut].to_vec();
            closed.extend_from_slice(&[0xff, 0xd9]);
            let path = dir.join("view01.jpg");
            std::fs::write(&path, &closed).expect("write");
            let e = read_error(&path);
            assert!(
                e.contains("view01.jpg") && e.contains("cut between two scans"),
                "{name} cut at {cut}: {e}"
            );
            let out = dir.join("out.png");
            Cmd::warp(dir.path(), "cpu", &h).io(&path, &out).fails(&[
                "view01.jpg",
                "component",
                "is complete",
            ]);
            assert!(!out.exists(), "{name} cut at {cut}: an output was written");
        }
        let path = dir.join("whole.jpg");
        std::fs::write(&path, &whole).expect("write");
        read_image(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn a_jpeg_cut_and_closed_with_an_end_marker_or_holed_is_refused_not_padded() {
    // "Repairing" a cut JPEG by appending FF D9 gets past the walk to EOI; the decoder would pad
    // the rest of the frame with grey and report success.
    let dir = TempDir::new("jpegeoi");
    let h = identity(&dir);
    let photos = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/photos");
    let mut streams = vec![(
        "generated".to_string(),
        jpeg(&frame(96, 64, PixelFormat::Rgb8, 4)),
    )];
    for name in [
        "building.jpg",
        "building_progressive.jpg",
        "building_restart.jpg",
    ] {
        streams.push((
            name.to_string(),
            std::fs::read(photos.join(name)).expect("asset"),
        ));
    }
    for (name, whole) in streams {
        let sos = jpeg_segments(&whole).last().expect("SOS").1;
        let mut closed = whole[..sos + (whole.len() - sos) / 2].to_vec();
        closed.extend_from_slice(&[0xff, 0xd9]);
        let mut holed = whole.clone();
        let (a, b) = (sos + (whole.len() - sos) / 3, sos + (whole.len() - sos) / 2);
        holed[a..b].fill(0);
        for (how, bytes) in [("closed", closed), ("holed", holed)] {
            let path = dir.join("view01.jpg");
            std::fs::write(&path, &bytes).expect("write");
            let e = read_error(&path);
            assert!(
                e.contains("view01.jpg") && (e.contains("ends early") || e.contains("damaged")),
                "{name} {how}: {e}"
            );
            let out = dir.join("out.png");
            Cmd::warp(dir.path(), "cpu", &h)
                .io(&path, &out)
                .fails(&["view01.jpg", "cannot decode"]);
            assert!(!out.exists(), "{name} {how}: an output was written");
        }
        let path = dir.join("whole.jpg");
        std::fs::write(&path, &whole).expect("write");
        read_image(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn a_truncated_jpeg_is_refused_even_with_a_whole_thumbnail_before_its_scan() {
    // The thumbnail's own EOI (FF D9) must not pass for the main image's.
    let dir = TempDir::new("jpegthumb");
    let thumbnail = jpeg(&frame(16, 12, PixelFormat::Rgb8, 2));
    let main = jpeg(&frame(96, 64, PixelFormat::Rgb8, 3));
    let whole = with_thumbnail(&main, &thumbnail);
    let path = dir.join("thumb.jpg");
    std::fs::write(&path, &whole).expect("write");
    let img = read_image(&path).expect("JPEG with a thumbnail");
    assert_eq!((img.width, img.height), (96, 64));
    std::fs::write(&path, &whole[..whole.len() - 200]).expect("write");
    let e = read_error(&path);
    assert!(e.contains("thumb.jpg") && e.contains("ends early"), "{e}");
}

#[test]
fn truncated_png_tiff_and_pnm_are_refused() {
    let dir = TempDir::new("cut");
    let h = identity(&dir);
    for (format, ext) in [
        (PixelFormat::Rgb8, "png"),
        (PixelFormat::Gray16, "png"),
        (PixelFormat::Rgb8, "tif"),
        (PixelFormat::Gray16, "tif"),
        (PixelFormat::Gray8, "pgm"),
        (PixelFormat::Rgb16, "ppm"),
        (PixelFormat::Rgba8, "pam"),
    ] {
        let name = format!("cut_{}.{ext}", format.name());
        let path = dir.join(&name);
        let whole = encode_image(&frame(64, 48, format, 4), &path).expect("encode");
        for cut in [whole.len() / 2, whole.len() - 1] {
            std::fs::write(&path, &whole[..cut]).expect("write");
            let e = read_error(&path);
            assert!(e.contains(&name), "{e}");
            assert!(e.contains("ends early"), "{name} cut at {cut}: {e}");
        }
        Cmd::warp(dir.path(), "cpu", &h)
            .io(&path, dir.join("out.png"))
            .fails(&[&name, "ends early"]);
    }
}

#[test]
fn a_decompression_bomb_is_refused_from_its_header() {
    let dir = TempDir::new("bomb");
    let h = identity(&dir);
    // A 16x16 gray JPEG whose header claims 65535 x 65535 (4.3 GB of gray8, inside the old limits).
    let bomb = jpeg_claiming(&jpeg(&frame(16, 16, PixelFormat::Gray8, 5)), 65535, 65535);
    let path = dir.join("big.jpg");
    std::fs::write(&path, &bomb).expect("write");
    let start = Instant::now();
    let e = read_error(&path);
    let library = start.elapsed();
    assert!(
        e.contains(
            "big.jpg: the header claims 65535x65535 pixels (4295 MP), over the 100 MP budget"
        ),
        "{e}"
    );
    let (out, tool) = Cmd::warp(dir.path(), "cpu", &h)
        .io(&path, dir.join("out.png"))
        .run_within(Duration::from_secs(20));
    assert_clean_failure(&out, &["big.jpg", "65535x65535", "100 MP budget"]);
    eprintln!("bomb refused in {library:?} (library), {tool:?} (tool)");
    assert!(library < Duration::from_secs(2), "library took {library:?}");
    assert!(tool < Duration::from_secs(2), "tool took {tool:?}");
    // The same for a PNG, and in memory.
    let png = png_claiming(65535, 65535);
    let path = dir.join("big.png");
    std::fs::write(&path, &png).expect("write");
    let start = Instant::now();
    let e = read_error(&path);
    assert!(
        e.contains("big.png: the header claims 65535x65535 pixels (4295 MP)"),
        "{e}"
    );
    // Sides of 2^31 - 1, which the PNG decoder refused as "Memory limit exceeded".
    std::fs::write(&path, png_claiming(i32::MAX as u32, i32::MAX as u32)).expect("write");
    let e = read_error(&path);
    assert!(
        e.contains("big.png: the header claims 2147483647x2147483647 pixels"),
        "{e}"
    );
    let e = decode_image(&bomb, "memory.jpg", &ReadOptions::default())
        .map(|i| i.width)
        .expect_err("bomb decoded from memory")
        .to_string();
    assert!(
        e.starts_with("memory.jpg: the header claims 65535x65535"),
        "{e}"
    );
    assert!(start.elapsed() < Duration::from_secs(2));
    // A budget raised past it admits the header, and the old side and byte limits still hold.
    let raised = ReadOptions {
        max_pixels: 200_000 * 200_000,
        ..ReadOptions::default()
    };
    std::fs::write(&path, png_claiming(200_000, 10)).expect("write");
    let e = read_image_with(&path, &raised)
        .map(|i| i.width)
        .expect_err("side");
    assert!(e.to_string().contains("65536 a side"), "{e}");
}

#[test]
fn a_frame_over_the_budget_or_of_another_size_than_expected_is_refused() {
    let dir = TempDir::new("budget");
    let img = frame(64, 48, PixelFormat::Rgb8, 11);
    let path = dir.join("view.jpg");
    write_image(&img, &path).expect("write");
    let bytes = std::fs::read(&path).expect("read");
    let refused = |options: &ReadOptions, needle: &str| {
        let e = read_image_with(&path, options)
            .map(|i| i.width)
            .expect_err(needle)
            .to_string();
        assert_eq!(e, format!("{}: {needle}", path.display()));
        let e = decode_image(&bytes, "view.jpg", options)
            .map(|i| i.width)
            .expect_err(needle)
            .to_string();
        assert_eq!(e, format!("view.jpg: {needle}"));
    };
    let small = ReadOptions {
        max_pixels: 3000,
        ..ReadOptions::default()
    };
    refused(
        &small,
        "the header claims 64x48 pixels (0.003072 MP), over the 0.003 MP budget",
    );
    let camera = ReadOptions {
        expected_size: Some((1024, 768)),
        ..ReadOptions::default()
    };
    refused(
        &camera,
        "is 64x48 but the camera file describes 1024x768 images",
    );
    // The expected size and a budget it fits pass, and give the same frame as `read_image`.
    let fits = ReadOptions {
        max_pixels: 64 * 48,
        expected_size: Some((64, 48)),
    };
    let a = read_image_with(&path, &fits).expect("fits");
    assert_eq!(a, read_image(&path).expect("default"));
    assert_eq!(a, decode_image(&bytes, "view.jpg", &fits).expect("memory"));
    assert_eq!(
        ReadOptions::default().max_pixels,
        DEFAULT_MAX_MEGAPIXELS * 1_000_000
    );
    // Bad settings are named by field.
    let zero = ReadOptions {
        max_pixels: 0,
        ..ReadOptions::default()
    };
    match read_image_with(&path, &zero) {
        Err(plumbline::Error::Setting { field, .. }) => assert_eq!(field, "max_pixels"),
        other => panic!("{:?}", other.map(|i| i.width)),
    }
    // Through the tool, the default budget admits ordinary frames (the other tests) and the empty
    // or foreign file is named.
    let h = identity(&dir);
    let empty = dir.write("empty.png", "");
    Cmd::warp(dir.path(), "cpu", &h)
        .io(&empty, dir.join("o.png"))
        .fails(&["empty.png", "empty"]);
    let gif = dir.write("anim.gif", "GIF89a\x01\x00\x01\x00");
    Cmd::warp(dir.path(), "cpu", &h)
        .io(&gif, dir.join("o.png"))
        .fails(&["anim.gif: is a GIF image"]);
}

#[test]
fn allocation_failure_is_an_error_not_an_abort() {
    // 2^31 x 2^20 RGBA16 is 16 PB: no allocator can give it, and asking must not abort.
    let e = Image::try_new(1 << 31, 1 << 20, PixelFormat::Rgba16)
        .map(|i| i.width)
        .expect_err("16 PB allocated")
        .to_string();
    assert_eq!(
        e,
        "image: cannot allocate 18014398510 MB for a 2147483648x1048576 rgba16 frame"
    );
    // Beyond any address space: the size itself does not fit.
    let e = Image::try_new(u32::MAX, u32::MAX, PixelFormat::Rgba16)
        .map(|i| i.width)
        .expect_err("overflow");
    assert!(e.to_string().starts_with("image: cannot allocate "), "{e}");
    // A failed reshape leaves the frame as it was; a reshape within the capacity allocates nothing.
    let mut img = Image::try_new(64, 48, PixelFormat::Rgb8).expect("small frame");
    assert!(img
        .try_reshape(1 << 31, 1 << 20, PixelFormat::Rgba16)
        .is_err());
    assert_eq!(
        (img.width, img.height, img.format),
        (64, 48, PixelFormat::Rgb8)
    );
    assert_eq!(img.data.len(), 64 * 48 * 3);
    let capacity = img.data.capacity();
    img.try_reshape(32, 48, PixelFormat::Rgba8)
        .expect("smaller");
    img.try_reshape(64, 48, PixelFormat::Rgb8).expect("back");
    assert_eq!(img.data.capacity(), capacity);
    assert_eq!(img, Image::new(64, 48, PixelFormat::Rgb8));
}

#[test]
fn special_files_are_refused_without_blocking() {
    let dir = TempDir::new("special");
    let h = identity(&dir);
    let fifo = dir.join("frame.png");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success(), "mkfifo failed");
    let (out, took) = Cmd::warp(dir.path(), "cpu", &h)
        .io(&fifo, dir.join("out.png"))
        .run_within(Duration::from_secs(10));
    assert_clean_failure(&out, &["frame.png: is not a regular file (a FIFO)"]);
    eprintln!("FIFO refused in {took:?}");
    assert!(took < Duration::from_secs(1), "FIFO refusal took {took:?}");
    // The library itself never blocks on it (a thread, so a hang fails the test, not the run).
    let (tx, rx) = std::sync::mpsc::channel();
    let f = fifo.clone();
    std::thread::spawn(move || {
        let _ = tx.send(read_image(&f).map(|_| ()).map_err(|e| e.to_string()));
    });
    let got = rx
        .recv_timeout(Duration::from_secs(2))
        .expect("read_image blocked on a FIFO");
    assert!(
        got.as_ref()
            .is_err_and(|e| e.contains("is not a regular file (a FIFO)")),
        "{got:?}"
    );
    // A folder, a dangling symlink, a character device.
    let folder = dir.join("frames.png");
    std::fs::create_dir(&folder).expect("mkdir");
    Cmd::warp(dir.path(), "cpu", &h)
        .io(&folder, dir.join("out.png"))
        .fails(&["frames.png: is not a regular file (a folder)"]);
    let dangling = dir.join("gone.png");
    std::os::unix::fs::symlink(dir.join("nothing-here.png"), &dangling).expect("symlink");
    Cmd::warp(dir.path(), "cpu", &h)
        .io(&dangling, dir.join("out.png"))
        .fails(&["gone.png", "No such file"]);
    if Path::new("/dev/zero").exists() {
        let (out, _) = Cmd::warp(dir.path(), "cpu", &h)
            .io("/dev/zero", dir.join("out.png"))
            .run_within(Duration::from_secs(10));
        assert_clean_failure(
            &out,
            &["/dev/zero: is not a regular file (a character device)"],
        );
    }
    // A symlink to a regular file is fine.
    let real = dir.join("real.png");
    write_image(&frame(8, 6, PixelFormat::Gray8, 6), &real).expect("write");
    let link = dir.join("link.png");
    std::os::unix::fs::symlink(&real, &link).expect("symlink");
    assert_eq!(read_image(&link).expect("symlink to a file").width, 8);
    assert!(!dir.join("out.png").exists());
}

#[test]
fn pnm_outputs_are_p5_and_p6_and_pam_is_p7() {
    let dir = TempDir::new("pnm");
    for (format, ext, magic) in [
        (PixelFormat::Gray8, "pgm", "P5"),
        (PixelFormat::Gray16, "pgm", "P5"),
        (PixelFormat::Rgb8, "ppm", "P6"),
        (PixelFormat::Rgb16, "ppm", "P6"),
        (PixelFormat::Gray8, "pnm", "P5"),
        (PixelFormat::Rgb16, "pnm", "P6"),
        (PixelFormat::GrayAlpha8, "pam", "P7"),
        (PixelFormat::GrayAlpha16, "pam", "P7"),
        (PixelFormat::Rgba8, "pam", "P7"),
        (PixelFormat::Rgba16, "pam", "P7"),
        (PixelFormat::Rgb8, "pam", "P7"),
    ] {
        let img = frame(33, 17, format, 7);
        let path = dir.join(&format!("rt_{}.{ext}", format.name()));
        write_image(&img, &path).expect("write");
        let bytes = std::fs::read(&path).expect("read back");
        assert_eq!(&bytes[..2], magic.as_bytes(), "{}", path.display());
        if magic != "P7" {
            let maxval = if format.bytes_per_channel() == 1 {
                255
            } else {
                65535
            };
            let header = format!("{magic}\n33 17\n{maxval}\n");
            assert!(
                bytes.starts_with(header.as_bytes()),
                "{}: header {:?}",
                path.display(),
                String::from_utf8_lossy(&bytes[..header.len().min(bytes.len())])
            );
            // 16-bit samples are big-endian, most significant byte first (the PNM spec).
            let body = &bytes[header.len()..];
            assert_eq!(body.len(), img.data.len());
            if format.bytes_per_channel() == 2 {
                assert_eq!([body[0], body[1]], [img.data[1], img.data[0]]);
            } else {
                assert_eq!(body, &img.data[..]);
            }
        }
        assert_eq!(
            read_image(&path).expect("re-read"),
            img,
            "{}",
            path.display()
        );
    }
    // Through the tool.
    let h = identity(&dir);
    let input = dir.join("in.png");
    write_image(&frame(40, 30, PixelFormat::Rgb8, 8), &input).expect("write");
    for (ext, magic) in [("ppm", "P6"), ("pnm", "P6"), ("pam", "P7")] {
        let output = dir.join(&format!("warped.{ext}"));
        Cmd::warp(dir.path(), "cpu", &h).io(&input, &output).ok();
        let bytes = std::fs::read(&output).expect("output");
        assert_eq!(&bytes[..2], magic.as_bytes(), "{ext}");
        assert_eq!(
            read_image(&output).expect("re-read").format,
            PixelFormat::Rgb8
        );
    }
}

#[test]
fn pnm_refuses_pixel_types_it_cannot_hold() {
    let dir = TempDir::new("pnmtypes");
    let refused = |format: PixelFormat, name: &str, needles: &[&str]| {
        let path = dir.join(name);
        let e = write_image(&frame(8, 6, format, 9), &path)
            .expect_err(&format!("{} as {name} accepted", format.name()))
            .to_string();
        assert!(e.starts_with(&format!("{}: ", path.display())), "{e}");
        for n in needles {
            assert!(
                e.contains(n),
                "{} as {name}: {e:?} lacks {n:?}",
                format.name()
            );
        }
        assert!(!path.exists());
    };
    for alpha in [
        PixelFormat::GrayAlpha8,
        PixelFormat::Rgba8,
        PixelFormat::Rgba16,
    ] {
        refused(alpha, "a.ppm", &[alpha.name(), ".pam", ".png"]);
        refused(alpha, "a.pgm", &[alpha.name(), ".pam", ".png"]);
        refused(alpha, "a.pnm", &[alpha.name(), ".pam", ".png"]);
    }
    refused(PixelFormat::Rgb8, "c.pgm", &["rgb8", ".ppm"]);
    refused(PixelFormat::Gray16, "g.ppm", &["gray16", ".pgm"]);
    refused(PixelFormat::Gray8, "b.pbm", &["extension"]);
    // A JPEG names the formats that hold the type: TIFF has no gray+alpha.
    refused(
        PixelFormat::GrayAlpha8,
        "a.jpg",
        &["gray-alpha8", "use .png or .pam"],
    );
    refused(PixelFormat::Rgba8, "a.jpg", &["rgba8", "use .png or .tif"]);
    // Through the tool: an RGBA frame asked for as .ppm.
    let h = identity(&dir);
    let input = dir.join("rgba.png");
    write_image(&frame(20, 10, PixelFormat::Rgba8, 10), &input).expect("write");
    Cmd::warp(dir.path(), "cpu", &h)
        .io(&input, dir.join("out.ppm"))
        .fails(&["out.ppm", "rgba8", ".pam", ".png"]);
}

/// Phones tag a JPEG with how they were held; plumbline keeps the pixels as stored (the sensor's
/// layout, fixed to the inclinometer), and where a camera file describes the frame with its sides
/// swapped, as OpenCV's `imread` turns such a file, the message names the tag.
#[test]
fn exif_orientation_is_not_applied_and_a_quarter_turn_is_named_when_the_sides_are_swapped() {
    let dir = TempDir::new("exif");
    let img = frame(64, 48, PixelFormat::Rgb8, 5);
    let plain = jpeg(&img);
    let stored = decode_image(&plain, "plain.jpg", &ReadOptions::default()).expect("plain");
    let swapped = ReadOptions {
        expected_size: Some((48, 64)),
        ..ReadOptions::default()
    };
    for tag in 1..=8u16 {
        let tagged = with_exif(&plain, &exif_orientation(tag));
        let path = dir.join(&format!("o{tag}.jpg"));
        std::fs::write(&path, &tagged).expect("write");
        // The same pixels, as stored, whatever the tag.
        assert_eq!(read_image(&path).expect("tagged"), stored, "tag {tag}");
        let e = read_image_with(&path, &swapped)
            .map(|i| i.width)
            .expect_err("sides swapped")
            .to_string();
        let plain_message = format!(
            "{}: is 64x48 but the camera file describes 48x64 images",
            path.display()
        );
        if tag >= 5 {
            // 5..=8 turn the frame a quarter (transpose, 90 CW, transverse, 90 CCW).
            assert!(e.starts_with(&plain_message), "{e}");
            assert!(
                e.contains(&format!("its EXIF orientation {tag} turns it to 48x64")),
                "{e}"
            );
            assert!(e.contains("IMREAD_IGNORE_ORIENTATION"), "{e}");
            assert_eq!(e.lines().count(), 1, "{e}");
            let m = decode_image(&tagged, "o.jpg", &swapped)
                .map(|i| i.width)
                .expect_err("sides swapped")
                .to_string();
            assert!(m.contains(&format!("EXIF orientation {tag}")), "{m}");
        } else {
            assert_eq!(e, plain_message);
        }
        // A size that is not the swapped one gets no word of the tag.
        let other = ReadOptions {
            expected_size: Some((32, 64)),
            ..ReadOptions::default()
        };
        let e = read_image_with(&path, &other)
            .map(|i| i.width)
            .expect_err("other size")
            .to_string();
        assert!(!e.contains("EXIF"), "{e}");
    }
    // A PNG's eXIf chunk is read the same way.
    let png_path = dir.join("view.png");
    write_image(&img, &png_path).expect("png");
    let png = std::fs::read(&png_path).expect("read png");
    let mut tagged_png = png[..33].to_vec();
    tagged_png.extend(png_chunk(b"eXIf", &exif_orientation(6)));
    tagged_png.extend_from_slice(&png[33..]);
    let tagged_path = dir.join("tagged.png");
    std::fs::write(&tagged_path, &tagged_png).expect("write");
    assert_eq!(
        read_image(&tagged_path).expect("tagged png"),
        read_image(&png_path).expect("png")
    );
    let e = read_image_with(&tagged_path, &swapped)
        .map(|i| i.width)
        .expect_err("sides swapped")
        .to_string();
    assert!(
        e.contains("its EXIF orientation 6 turns it to 48x64"),
        "{e}"
    );
    // Through the tool: the frame levelled as stored, and the swapped camera's refusal names the
    // tag.
    let tagged = dir.join("o6.jpg");
    let cam = |w: u32, h: u32| {
        dir.write(
            &format!("cam{w}x{h}.json"),
            &format!(
                r#"{{"width": {w}, "height": {h}, "fx": 60, "fy": 60, "cx": {}, "cy": {},
                   "distortion": {{"model": "division", "lambda": 0}}}}"#,
                w as f64 / 2.0,
                h as f64 / 2.0
            ),
        )
    };
    let calib = dir.write(
        "calib.json",
        r#"{"R_ic": [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}"#,
    );
    Cmd::correct(dir.path(), "cpu", cam(64, 48), &calib, "1,-2")
        .io(&tagged, dir.join("levelled.png"))
        .ok();
    assert_eq!(
        read_image(&dir.join("levelled.png")).expect("out").width,
        64
    );
    Cmd::correct(dir.path(), "cpu", cam(48, 64), &calib, "1,-2")
        .io(&tagged, dir.join("refused.png"))
        .fails(&["o6.jpg", "EXIF orientation 6", "as stored"]);
    assert!(!dir.join("refused.png").exists());
}

/// One image of a hand-made TIFF: `w x h` gray samples of `bits` bits (`float`: IEEE floats), and
/// its `NewSubfileType` where it has one.
#[derive(Clone, Copy)]
struct Page {
    w: u32,
    h: u32,
    bits: u16,
    float: bool,
    subfile: Option<u32>,
    fill_order: Option<u64>,
}

impl Page {
    fn gray8(w: u32, h: u32) -> Self {
        Page {
            w,
            h,
            bits: 8,
            float: false,
            subfile: None,
            fill_order: None,
        }
    }
}

/// A TIFF of `pages` (each one uncompressed strip after its directory), in either byte order,
/// classic or BigTIFF, as cameras, scanners and image tools write them.
fn tiff_file(pages: &[Page], big_endian: bool, big_tiff: bool) -> Vec<u8> {
    let word = if big_tiff { 8 } else { 4 };
    let put = |out: &mut Vec<u8>, v: u64, n: usize| {
        let b = if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        if big_endian {
            out.extend_from_slice(&b[8 - n..]);
        } else {
            out.extend_from_slice(&b[..n]);
        }
    };
    let mut out = if big_endian {
        b"MM".to_vec()
    } else {
        b"II".to_vec()
    };
    let header = if big_tiff { 16 } else { 8 };
    if big_tiff {
        put(&mut out, 43, 2);
        put(&mut out, 8, 2);
        put(&mut out, 0, 2);
    } else {
        put(&mut out, 42, 2);
    }
    put(&mut out, header as u64, word);
    for (n, p) in pages.iter().enumerate() {
        // (tag, SHORT?, value)
        let mut entries: Vec<(u16, bool, u64)> = Vec::new();
        if let Some(kind) = p.subfile {
            entries.push((254, false, kind.into()));
        }
        let data_len = (p.w * p.h * u32::from(p.bits) / 8) as u64;
        let count = 8 + usize::from(p.subfile.is_some()) + usize::from(p.fill_order.is_some());
        let entry_bytes = if big_tiff { 20 } else { 12 };
        let ifd_len = if big_tiff { 8 } else { 2 } + count * entry_bytes + word;
        let data_at = (out.len() + ifd_len) as u64;
        entries.extend([
            (256, false, p.w.into()),
            (257, false, p.h.into()),
            (258, true, p.bits.into()),
            (262, true, 1),
        ]);
        entries.extend(p.fill_order.map(|f| (266, true, f)));
        entries.extend([
            (273, false, data_at),
            (278, false, p.h.into()),
            (279, false, data_len),
            (339, true, if p.float { 3 } else { 1 }),
        ]);
        put(&mut out, entries.len() as u64, if big_tiff { 8 } else { 2 });
        for (tag, short, value) in entries {
            put(&mut out, tag.into(), 2);
            put(&mut out, if short { 3 } else { 4 }, 2);
            put(&mut out, 1, word);
            if short {
                put(&mut out, value, 2);
                out.extend(std::iter::repeat_n(0, word - 2));
            } else {
                put(&mut out, value, 4);
                out.extend(std::iter::repeat_n(0, word - 4));
            }
        }
        let next = if n + 1 < pages.len() {
            data_at + data_len
        } else {
            0
        };
        put(&mut out, next, word);
        assert_eq!(out.len() as u64, data_at);
        out.extend((0..data_len).map(|i| (i * 7 % 251) as u8));
    }
    out
}

/// A single-page 32-bit float gray TIFF.
fn float_tiff(w: u32, h: u32) -> Vec<u8> {
    let page = Page {
        bits: 32,
        float: true,
        ..Page::gray8(w, h)
    };
    tiff_file(&[page], false, false)
}

/// A stack of frames in one TIFF is refused (decoders read the first page and drop the rest),
/// counting its full-resolution images in either byte order, classic or BigTIFF; a preview page
/// (`NewSubfileType` reduced resolution) or a transparency mask beside one frame is no second frame.
#[test]
fn a_multi_page_tiff_is_refused_and_a_preview_page_is_not_a_frame() {
    let dir = TempDir::new("pages");
    let frame = Page::gray8(16, 8);
    let preview = Page {
        subfile: Some(1),
        ..Page::gray8(4, 2)
    };
    let mask = Page {
        subfile: Some(4),
        ..Page::gray8(16, 8)
    };
    let full = Page {
        subfile: Some(0),
        ..frame
    };
    let h = identity(&dir);
    for big_endian in [false, true] {
        for big_tiff in [false, true] {
            let tag = format!(
                "{}{}",
                if big_endian { "mm" } else { "ii" },
                if big_tiff { "_big" } else { "" }
            );
            let cases: [(&[Page], usize); 5] = [
                (&[frame], 1),
                (&[frame, preview], 1),
                (&[frame, mask, preview], 1),
                (&[frame, frame], 2),
                (&[frame, preview, full, frame], 3),
            ];
            for (k, (pages, frames)) in cases.into_iter().enumerate() {
                let name = format!("{tag}_{k}.tif");
                let path = dir.join(&name);
                let bytes = tiff_file(pages, big_endian, big_tiff);
                std::fs::write(&path, &bytes).expect("write");
                if frames == 1 {
                    let img = read_image(&path).expect(&name);
                    assert_eq!((img.width, img.height), (16, 8), "{name}");
                    assert_eq!(img.data[..3], [0, 7, 14], "{name}");
                    continue;
                }
                let needle = format!("holds {frames} images (a multi-page TIFF)");
                let e = read_error(&path);
                assert_eq!(
                    e,
                    format!(
                        "{}: {needle}, and plumbline reads one frame a file: split it first \
                         (e.g. libtiff's `tiffsplit`)",
                        path.display()
                    )
                );
                let m = decode_image(&bytes, &name, &ReadOptions::default())
                    .map(|i| i.width)
                    .expect_err(&name)
                    .to_string();
                assert!(m.contains(&needle), "{m}");
                Cmd::warp(dir.path(), "cpu", &h)
                    .io(&path, dir.join("out.png"))
                    .fails(&[&name, &needle]);
                assert!(!dir.join("out.png").exists());
            }
        }
    }
    // A chain that loops back on itself ends the walk (no hang): one frame, as decoders see it.
    let mut looped = tiff_file(&[frame], false, false);
    let last = looped.len() - 16 * 8 - 4;
    looped[last..last + 4].copy_from_slice(&8u32.to_le_bytes());
    let path = dir.join("loop.tif");
    std::fs::write(&path, &looped).expect("write");
    let _ = read_image(&path);
    // A `NewSubfileType` typed LONG8 in a classic TIFF (8 bytes claimed in a 4-byte field) is read
    // from its field, not past it: the preview page still counts as none.
    let mut long8 = tiff_file(&[frame, preview], false, false);
    let second = 8 + 2 + 8 * 12 + 4 + 16 * 8;
    assert_eq!(long8[second + 2..second + 4], 254u16.to_le_bytes());
    long8[second + 4..second + 6].copy_from_slice(&16u16.to_le_bytes());
    let path = dir.join("long8.tif");
    std::fs::write(&path, &long8).expect("write");
    assert_eq!(read_image(&path).expect("long8").width, 16);
}

/// A TIFF whose first directory is a preview (DNG-like: the full image after it or in a SubIFD)
/// would be read as the preview; an animated PNG as its first frame. Both are refused by name.
#[test]
fn a_tiff_led_by_its_preview_and_an_animated_png_are_refused() {
    let dir = TempDir::new("previewfirst");
    let h = identity(&dir);
    let preview = Page {
        subfile: Some(1),
        ..Page::gray8(4, 2)
    };
    for pages in [vec![preview, Page::gray8(16, 8)], vec![preview]] {
        let path = dir.join("dng_like.tif");
        std::fs::write(&path, tiff_file(&pages, false, false)).expect("write");
        let e = read_error(&path);
        assert!(
            e.contains("first image is a reduced-resolution preview"),
            "{e}"
        );
        Cmd::warp(dir.path(), "cpu", &h)
            .io(&path, dir.join("out.png"))
            .fails(&["dng_like.tif", "preview"]);
        assert!(!dir.join("out.png").exists());
    }
    // An APNG: acTL (3 frames) before the image data of a whole PNG.
    let whole = {
        let p = dir.join("still.png");
        write_image(&frame(16, 8, PixelFormat::Gray8, 3), &p).expect("write");
        std::fs::read(&p).expect("read")
    };
    let mut actl = 3u32.to_be_bytes().to_vec();
    actl.extend_from_slice(&0u32.to_be_bytes());
    let ihdr_end = 8 + 12 + 13;
    let mut animated = whole[..ihdr_end].to_vec();
    animated.extend(png_chunk(b"acTL", &actl));
    animated.extend_from_slice(&whole[ihdr_end..]);
    let path = dir.join("anim.png");
    std::fs::write(&path, &animated).expect("write");
    let e = read_error(&path);
    assert!(e.contains("animated PNG of 3 frames"), "{e}");
    // One frame's acTL is a still.
    let mut one = whole[..ihdr_end].to_vec();
    actl[..4].copy_from_slice(&1u32.to_be_bytes());
    one.extend(png_chunk(b"acTL", &actl));
    one.extend_from_slice(&whole[ihdr_end..]);
    std::fs::write(&path, &one).expect("write");
    read_image(&path).expect("a one-frame APNG");
}

/// A pixel type no decoder here reads (float samples) is named as unsupported, listing those that
/// are, not reported as a decoder's bare complaint.
#[test]
fn an_unsupported_pixel_type_is_named() {
    let dir = TempDir::new("float");
    let path = dir.join("float.tif");
    std::fs::write(&path, float_tiff(16, 8)).expect("write");
    let e = read_error(&path);
    assert!(
        e.starts_with(&format!("{}: unsupported TIFF (", path.display())),
        "{e}"
    );
    assert!(
        e.contains("not gray+alpha") && e.contains("float samples"),
        "{e}"
    );
    assert!(
        e.ends_with("save it as PNG (which keeps every type plumbline handles)"),
        "{e}"
    );
    Cmd::warp(dir.path(), "cpu", identity(&dir))
        .io(&path, dir.join("out.png"))
        .fails(&["float.tif", "unsupported TIFF"]);
    assert!(!dir.join("out.png").exists());
}

/// An arithmetic-coded JPEG (`assets/photos/building_arithmetic.jpg`, `building.jpg` re-coded by
/// `jpegtran -arithmetic`, losslessly): the default build's decoder does not read the coding, and
/// says so with the lossless way back, instead of "Parsing of the following header `DAC` is not
/// supported"; the `turbojpeg` build reads it, every pixel as the Huffman-coded file's.
#[test]
fn an_arithmetic_coded_jpeg_is_named_or_read() {
    let dir = TempDir::new("arithmetic");
    let photos = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/photos");
    let arithmetic = photos.join("building_arithmetic.jpg");
    let segments = jpeg_segments(&std::fs::read(&arithmetic).expect("asset"));
    assert!(
        segments.iter().any(|&(m, _)| m == 0xc9 || m == 0xca),
        "the asset is not arithmetic-coded: {segments:?}"
    );
    if cfg!(feature = "turbojpeg") {
        let huffman = read_image(&photos.join("building.jpg")).expect("huffman");
        let decoded = read_image(&arithmetic).expect("the turbojpeg build reads it");
        assert_eq!(
            (decoded.width, decoded.height, decoded.format),
            (huffman.width, huffman.height, huffman.format)
        );
        assert!(decoded.data == huffman.data, "pixels differ");
        return;
    }
    let e = read_error(&arithmetic);
    assert!(
        e.starts_with(&format!(
            "{}: unsupported image: arithmetic-coded JPEG",
            arithmetic.display()
        )),
        "{e}"
    );
    assert!(
        e.contains("jpegtran -optimize") && e.contains("turbojpeg"),
        "{e}"
    );
    Cmd::warp(dir.path(), "cpu", identity(&dir))
        .io(&arithmetic, dir.join("out.png"))
        .fails(&["building_arithmetic.jpg", "arithmetic-coded JPEG"]);
    assert!(!dir.join("out.png").exists());
}

#[test]
fn a_palette_tiff_is_refused_in_words_of_its_own() {
    let dir = TempDir::new("tiff-palette");
    // A gray TIFF whose PhotometricInterpretation is made 3 (a palette), as Pillow's mode P and
    // scanners write indexed colour: the decoder refuses it in its own words, which are not shown.
    let mut bytes = tiff_file(&[Page::gray8(16, 8)], false, false);
    let n = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let photometric = (0..n)
        .map(|k| 10 + 12 * k)
        .find(|&e| bytes[e..e + 2] == 262u16.to_le_bytes())
        .expect("a PhotometricInterpretation entry")
        + 8;
    bytes[photometric] = 3;
    let path = dir.join("indexed.tif");
    std::fs::write(&path, &bytes).expect("write");
    let e = read_error(&path);
    assert!(
        e.contains("indexed.tif")
            && e.contains("palette")
            && e.contains("tiff2rgba")
            && !e.contains("RGBPalette"),
        "{e}"
    );
}

/// What a TIFF's `ExtraSamples` and `FillOrder` say of its samples, which decoders ignore: an
/// associated (premultiplied) alpha is divided out, as libtiff's readers do; an extra sample of
/// unspecified meaning (which decoders drop) and bits in reversed order are refused by name.
#[test]
fn a_tiffs_premultiplied_alpha_is_divided_out_and_unread_samples_are_refused() {
    let dir = TempDir::new("tiff-samples");
    // Straight RGBA with every alpha from 0 to 255, premultiplied as a compositor stores it.
    let (w, h) = (64u32, 4u32);
    let straight: Vec<u8> = (0..w * h)
        .flat_map(|i| {
            let a = (i % 256) as u8;
            [(i * 37 % 256) as u8, (i * 91 % 256) as u8, 200, a]
        })
        .collect();
    let straight = Image::from_raw(w, h, PixelFormat::Rgba8, straight).expect("image");
    let mut premultiplied = straight.clone();
    for px in premultiplied.data.chunks_exact_mut(4) {
        let a = u32::from(px[3]);
        for c in &mut px[..3] {
            *c = ((u32::from(*c) * a + 127) / 255) as u8;
        }
    }
    let path = dir.join("assoc.tif");
    write_image(&premultiplied, &path).expect("write");
    // The writer declares ExtraSamples 2 (unassociated): made 1 (associated), then 0 (unspecified).
    let mut bytes = std::fs::read(&path).expect("bytes");
    let at = u32::from_le_bytes(bytes[4..8].try_into().expect("offset")) as usize;
    let n = u16::from_le_bytes([bytes[at], bytes[at + 1]]) as usize;
    let extra = (0..n)
        .map(|k| at + 2 + 12 * k)
        .find(|&e| bytes[e..e + 2] == 338u16.to_le_bytes())
        .expect("an ExtraSamples entry")
        + 8;
    bytes[extra] = 1;
    std::fs::write(&path, &bytes).expect("write");
    let back = read_image(&path).expect("associated alpha");
    assert_eq!(back.format, PixelFormat::Rgba8);
    let decoded = decode_image(&bytes, "assoc.tif", &ReadOptions::default()).expect("memory");
    assert!(
        decoded.data == back.data,
        "the file and memory readers agree"
    );
    // Dividing out the rounding of an 8-bit premultiplication: within 255 / (2 alpha) + 1 levels.
    let mut worst = 0i32;
    for (got, want) in back.data.chunks_exact(4).zip(straight.data.chunks_exact(4)) {
        let a = i32::from(want[3]);
        assert_eq!(got[3], want[3], "alpha kept");
        let bound = if a == 0 { 255 } else { 255 / (2 * a) + 1 };
        for c in 0..3 {
            let e = (i32::from(got[c]) - i32::from(want[c])).abs();
            assert!(e <= bound, "alpha {a}: {} for {}", got[c], want[c]);
            if a >= 64 {
                worst = worst.max(e);
            }
        }
    }
    assert!(worst <= 2, "at alpha >= 64 off by {worst}");
    bytes[extra] = 0;
    std::fs::write(&path, &bytes).expect("write");
    let e = read_error(&path);
    assert!(
        e.contains("assoc.tif") && e.contains("unspecified meaning"),
        "{e}"
    );
    let reversed = dir.join("fill2.tif");
    let page = Page {
        fill_order: Some(2),
        ..Page::gray8(16, 8)
    };
    std::fs::write(&reversed, tiff_file(&[page], false, false)).expect("write");
    let e = read_error(&reversed);
    assert!(e.contains("fill2.tif") && e.contains("FillOrder 2"), "{e}");
    let usual = Page {
        fill_order: Some(1),
        ..page
    };
    std::fs::write(&reversed, tiff_file(&[usual], true, true)).expect("write");
    assert_eq!(read_image(&reversed).expect("FillOrder 1").width, 16);
}

/// The TIFF writer: every type it keeps reads back exactly (one strip and many), RGBA declares its
/// alpha (`ExtraSamples` = 2, unassociated, as TIFF 6.0 requires of a fourth sample and as Pillow
/// writes it), the resolution fields the baseline requires (72 pixels per inch, libtiff's
/// `tiffinfo` shows them), and no tag an uncompressed file does not need (no `Predictor`).
#[test]
fn tiff_output_is_baseline_with_its_alpha_declared() {
    let dir = TempDir::new("tiffout");
    let tags = |bytes: &[u8]| -> Vec<(u16, u32)> {
        let at = u32::from_le_bytes(bytes[4..8].try_into().expect("offset")) as usize;
        let n = u16::from_le_bytes([bytes[at], bytes[at + 1]]) as usize;
        (0..n)
            .map(|k| {
                let e = &bytes[at + 2 + 12 * k..at + 14 + 12 * k];
                let tag = u16::from_le_bytes([e[0], e[1]]);
                (tag, u32::from_le_bytes(e[8..12].try_into().expect("value")))
            })
            .collect()
    };
    for (format, w, h) in [
        (PixelFormat::Rgba8, 33, 7),
        (PixelFormat::Rgb8, 5, 3),
        (PixelFormat::Gray16, 300, 700),
        (PixelFormat::Rgba16, 1000, 300),
        (PixelFormat::Gray8, 1, 1),
    ] {
        let img = frame(w, h, format, 9);
        let path = dir.join("out.tif");
        write_image(&img, &path).expect("write");
        let back = read_image(&path).expect("read");
        assert_eq!((back.format, back.width, back.height), (format, w, h));
        assert!(back.data == img.data, "{format:?} {w}x{h} round trip");
        let bytes = std::fs::read(&path).expect("bytes");
        let t = tags(&bytes);
        let alpha = matches!(format, PixelFormat::Rgba8 | PixelFormat::Rgba16);
        assert!(t.contains(&(296, 2)), "ResolutionUnit inch: {t:?}");
        for tag in [282u16, 283] {
            let &(_, at) = t.iter().find(|e| e.0 == tag).expect("resolution written");
            let at = at as usize;
            let rational = [&bytes[at..at + 4], &bytes[at + 4..at + 8]]
                .map(|b| u32::from_le_bytes(b.try_into().expect("rational")));
            assert_eq!(rational, [72, 1], "{format:?}: tag {tag}");
        }
        assert_eq!(t.contains(&(338, 2)), alpha, "{format:?}: {t:?}");
        assert!(
            !t.iter().any(|&(tag, _)| tag == 317),
            "Predictor written: {t:?}"
        );
        assert!(
            t.windows(2).all(|p| p[0].0 < p[1].0),
            "tags in order: {t:?}"
        );
    }
}

/// A stream of PNM images in one file (`ffmpeg -f image2pipe -c:v pgm`, `cat`): the decoders read
/// the first and drop the rest; refused, whichever reader takes the kind, from a file and from
/// memory. Whitespace after the last sample is not another image.
#[test]
fn a_pnm_file_holding_more_than_one_image_is_refused() {
    let dir = TempDir::new("pnm-stream");
    let one = |magic: &str, maxval: u32, samples: &[u8]| {
        [format!("{magic}\n2 1\n{maxval}\n").as_bytes(), samples].concat()
    };
    let p5 = one("P5", 255, &[1, 2]);
    let p5_10bit = one("P5", 1023, &[0, 1, 3, 255]);
    let p2 = one("P2", 255, b"1 2\n");
    let pam = b"P7\nWIDTH 2\nHEIGHT 1\nDEPTH 1\nMAXVAL 255\nTUPLTYPE GRAYSCALE\nENDHDR\n\x01\x02"
        .to_vec();
    for (name, first) in [
        ("p5.pgm", &p5),
        ("p5_10bit.pgm", &p5_10bit),
        ("p2.pgm", &p2),
        ("frame.pam", &pam),
    ] {
        let path = dir.join(name);
        let trailing = [&first[..], b"\n\n"].concat();
        std::fs::write(&path, &trailing).expect("write");
        assert_eq!(
            read_image(&path).expect(name).width,
            2,
            "{name} with a newline after"
        );
        let two = [&first[..], &first[..]].concat();
        std::fs::write(&path, &two).expect("write");
        let needle = "holds more than one image";
        let e = read_error(&path);
        assert!(e.contains(needle) && e.contains(name), "{e}");
        let m = decode_image(&two, name, &ReadOptions::default())
            .map(|i| i.width)
            .expect_err(name)
            .to_string();
        assert!(m.contains(needle), "{m}");
    }
}

/// A PGM/PPM of another maxval (10-bit, 12-bit) is scaled by the decoder, which would clamp a sample
/// above its maxval silently: refused, naming the sample, from a file and from memory.
#[test]
fn a_pnm_sample_above_its_maxval_is_refused_not_clamped() {
    let dir = TempDir::new("maxval");
    let mut within = b"P5\n3 2\n1023\n".to_vec();
    for v in [0u16, 1023, 512, 7, 1000, 1] {
        within.extend_from_slice(&v.to_be_bytes());
    }
    let mut over = within.clone();
    let last = over.len() - 2;
    over[last..].copy_from_slice(&2000u16.to_be_bytes());
    let mut over8 = b"P6\n1 1\n100\n".to_vec();
    over8.extend_from_slice(&[5, 101, 7]);
    // Plain (ASCII) and PAM files are parsed by the decoder, which clamps as well.
    let plain = b"P2\n3 2\n100\n0 100 50\n7 99 1\n".to_vec();
    let plain_over = b"P3 1 2 100 1 2 3\n4 5 300\n".to_vec();
    let pam_header = b"P7\nWIDTH 3\nHEIGHT 2\nDEPTH 1\nMAXVAL 1023\nTUPLTYPE GRAYSCALE\nENDHDR\n";
    let pam = [&pam_header[..], &within[within.len() - 12..]].concat();
    let pam_over = [&pam_header[..], &over[over.len() - 12..]].concat();
    for (name, bytes, refused) in [
        ("within.pgm", &within, None),
        ("plain.pgm", &plain, None),
        ("within.pam", &pam, None),
        (
            "plain_over.ppm",
            &plain_over,
            Some("sample 5 is 300, above the header's maxval 100"),
        ),
        (
            "over.pam",
            &pam_over,
            Some("sample 5 is 2000, above the header's maxval 1023"),
        ),
        (
            "over.pgm",
            &over,
            Some("sample 5 is 2000, above the header's maxval 1023"),
        ),
        (
            "over8.ppm",
            &over8,
            Some("sample 1 is 101, above the header's maxval 100"),
        ),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).expect("write");
        match refused {
            None => {
                let img = read_image(&path).expect(name);
                assert_eq!((img.width, img.height), (3, 2), "{name}");
            }
            Some(needle) => {
                let e = read_error(&path);
                assert!(e.contains(needle), "{e}");
                let m = decode_image(bytes, name, &ReadOptions::default())
                    .map(|i| i.width)
                    .expect_err(name)
                    .to_string();
                assert!(m.contains(needle), "{m}");
            }
        }
    }
}
