//! Video in and out through the system's `ffmpeg` and `ffprobe` (an ordinary runtime dependency:
//! frames travel as raw video through pipes, so nothing is linked): any container and codec they
//! read and write. The input is probed for its size, frame rate and sample depth; frames are decoded
//! to 8-bit RGB, or 16-bit RGB (`rgb48le`) where the source has more than 8 bits a sample; the output
//! keeps the frame rate, and is written to a temporary beside it and renamed when `ffmpeg` finished,
//! so it is whole or absent.
//!
//! The video is the file's first video stream that is not a cover picture (`ffmpeg`'s `V:0`).
//!
//! Frame times are `index / fps` from the video's start: frames are decoded at that constant rate
//! through `ffmpeg`'s `fps` filter, which puts each frame at the time nearest its timestamp, fills a
//! gap of a variable-rate video with repeats of the frame before it and drops frames that share a
//! time. (The raw pipe's own constant-rate timing, used before, showed the frame after a gap one
//! frame early.) Decoding runs through the last frame's slot whatever end time the container
//! gives (`frames_through_last`). The rate is the stream's `r_frame_rate`, or its `avg_frame_rate` where the average
//! is under [`AVERAGE_RATE_BELOW`] and `r_frame_rate` is over [`TIMEBASE_RATE_ABOVE`] (a millisecond
//! timebase's `1000/1`), as `ffmpeg` itself guesses it ([`frame_rate`]).
//!
//! Frames are decoded as stored (`-noautorotate`), never turned by the container's display rotation
//! (phones tag portrait video with one): the stored layout is the sensor's, fixed to the camera body
//! and its inclinometer, and it is the size `ffprobe` reports. (`ffmpeg` turns such frames for
//! display by default, which piped a 320x240 video as 240x320 frames into 320x240 buffers, scrambling
//! every row.) The rotation is read ([`VideoInfo::rotation`]); a writer can tag its output with one
//! ([`VideoWriter::create_rotated`]), but a levelled video gets none
//! ([`crate::correct::correct_video`]): its frames are upright as stored, and a player turning them
//! by the input's rotation would turn them away from upright.
//!
//! Damaged video that `ffmpeg` notices is refused, never concealed: it decodes at `-v
//! level+warning`, and any error it writes (silent on a sound stream), or a warning that it passed
//! corrupt data on ("Packet corrupt", "corrupt decoded frame"), stops the video with that message
//! (a cut-off transport stream's last frame, or bytes damaged mid-stream, decode as smeared or grey
//! blocks, and `ffmpeg` exits 0). Damage no layer reports (bytes changed inside an HEVC or VP9
//! frame of a container without checksums) decodes without a word and cannot be told from
//! picture. The messages are read as they come, on a thread of their own.
//!
//! An interlaced stream (`ffprobe`'s `field_order` `tt`, `bb`, `tb` or `bt`) is deinterlaced by
//! `bwdif` into one progressive frame a frame before levelling, and the output is progressive. A
//! stream whose frames change size mid-stream is refused where the size changes, never rescaled
//! ([`VideoInfo::interlaced`], the filters of `decode_filters`).
//!
//! MP4, MOV, MPEG-TS and Matroska are written as H.264 in 4:2:0 (8 or 10 bits), what players
//! expect, or 4:4:4 where a side is odd (`libx264` has no 4:2:0 of an odd side), WebM as VP9 in
//! 4:2:0 (profile 0, or 2 for 10 bits), each with the input's colour matrix, range and tags; AVI
//! and MPEG take `ffmpeg`'s codec for them, 8 bits only ([`eight_bit_codec`]). A `.m2ts` or `.mts` gets BDAV's 192-byte packets.
//! The sound of the input is carried over ([`VideoWriter::keep_audio_of`]); its other streams
//! (subtitles, data, a cover picture) are not, and are listed ([`VideoInfo::dropped`]).

use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::thread::JoinHandle;

use crate::error::{Error, Result};
use crate::image::{Image, PixelFormat};

/// File extensions a video is written with, and the `ffmpeg` muxer of each. Any file `ffprobe`
/// finds a video stream in is read, whatever its name (`.MTS`, `.3gp`, `.mxf`, ...).
pub const VIDEO_EXTENSIONS: [(&str, &str); 11] = [
    ("mp4", "mp4"),
    ("m4v", "mp4"),
    ("mov", "mov"),
    ("mkv", "matroska"),
    ("webm", "webm"),
    ("avi", "avi"),
    ("ts", "mpegts"),
    ("mts", "mpegts"),
    ("m2ts", "mpegts"),
    ("mpg", "mpeg"),
    ("mpeg", "mpeg"),
];

/// The codec a video named `path` is written in where it holds only 8 bits a sample (AVI and
/// MPEG take `ffmpeg`'s codec for them, MPEG-4 Part 2 and MPEG-1, both 8-bit 4:2:0); `None` for
/// the containers written as H.264 or VP9, 10 bits where the frames have more than 8.
pub fn eight_bit_codec(path: &Path) -> Option<&'static str> {
    match muxer_for(path)? {
        "avi" => Some("an AVI is written as MPEG-4 Part 2"),
        "mpeg" => Some("an MPEG is written as MPEG-1 video"),
        _ => None,
    }
}

/// Whether `path` has the name of a video plumbline writes (its extension, [`VIDEO_EXTENSIONS`]).
pub fn is_video(path: &Path) -> bool {
    muxer_for(path).is_some()
}

fn muxer_for(path: &Path) -> Option<&'static str> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    VIDEO_EXTENSIONS
        .iter()
        .find(|(e, _)| *e == ext)
        .map(|(_, m)| *m)
}

/// What `ffprobe` says of a video's first video stream.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoInfo {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Frames per second ([`frame_rate`]).
    pub fps: f64,
    /// The rate as `ffmpeg` writes it (`30000/1001`).
    pub rate: String,
    /// Whether samples have more than 8 bits (decoded as 16-bit RGB).
    pub deep: bool,
    /// The stream's pixel format as `ffprobe` names it.
    pub pix_fmt: String,
    /// The display rotation the container asks players for, whole degrees as `ffprobe` gives it
    /// (the display matrix's `rotation`; 0 without one). Frames are decoded as stored, not turned.
    pub rotation: i32,
    /// The codec of the file's first audio stream (`aac`, `pcm_s16le`, ...), `None` without sound.
    pub audio: Option<String>,
    /// The file's streams a levelled video does not carry, each as its kind and codec
    /// (`subtitle (mov_text)`, `data (bin_data)`, `video (mjpeg, a cover picture)`): all but the
    /// video stream levelled and the sound.
    pub dropped: Vec<String>,
    /// The sample (pixel) aspect ratio where it is not square (`(4, 3)`: anamorphic), which
    /// players stretch the frames by; `None` for square pixels or none given.
    pub sample_aspect: Option<(u32, u32)>,
    /// The stream's colour tags, as `ffprobe` names them.
    pub colour: ColourTags,
    /// The field order of an interlaced stream (`tt`, `bb`, `tb` or `bt`, `ffprobe`'s
    /// `field_order`), whose frames are deinterlaced before levelling; `None` for progressive
    /// video (or an order not given).
    pub interlaced: Option<String>,
    /// The stream's time base as `ffprobe` gives it (`1/90000`): with the start time, where
    /// decoding puts the last frame's slot (`frames_through_last`).
    pub time_base: Option<String>,
    /// The file's start time in seconds as `ffprobe` gives it (`0.000000`), which `ffmpeg`
    /// counts frame times from.
    pub start_time: Option<String>,
}

/// A video stream's colour description (`ffprobe`'s names; `None` where unknown or unspecified):
/// which matrix turns its YUV into RGB, its primaries, its transfer curve and its range. A
/// levelled video is converted back to YUV with the same matrix and range and carries the same
/// tags, so players show its colours as they showed the input's.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ColourTags {
    /// The YUV matrix (`bt709`, `smpte170m`, `bt2020nc`, ...).
    pub space: Option<String>,
    /// The primaries (`bt709`, `bt2020`, ...).
    pub primaries: Option<String>,
    /// The transfer curve (`bt709`, `smpte2084`, `arib-std-b67`, ...).
    pub transfer: Option<String>,
    /// `tv` (limited) or `pc` (full).
    pub range: Option<String>,
}

impl ColourTags {
    /// `swscale`'s name for the matrix (`scale=out_color_matrix=`), where it has one.
    fn scale_matrix(&self) -> Option<&'static str> {
        Some(match self.space.as_deref()? {
            "bt709" => "bt709",
            "smpte170m" | "bt470bg" => "bt601",
            "fcc" => "fcc",
            "smpte240m" => "smpte240m",
            "bt2020nc" | "bt2020c" => "bt2020",
            _ => return None,
        })
    }
}

impl VideoInfo {
    /// The pixel type frames are decoded to.
    pub fn format(&self) -> PixelFormat {
        if self.deep {
            PixelFormat::Rgb16
        } else {
            PixelFormat::Rgb8
        }
    }
}

/// `path` as `ffmpeg` and `ffprobe` take it: behind the `file:` protocol, so that a name with a
/// colon (`2024-01-01T12:30:00.mp4`, as cameras name clips) is not read as a protocol
/// (`Protocol not found`).
fn ff_path(path: &Path) -> std::ffi::OsString {
    let mut p = std::ffi::OsString::from("file:");
    p.push(path.as_os_str());
    p
}

/// The one line a missing tool gives.
fn missing(tool: &str, e: std::io::Error) -> Error {
    Error::invalid(
        tool,
        format!(
            "cannot be run ({e}): video needs the system's ffmpeg and ffprobe (e.g. `apt-get install \
             ffmpeg`)"
        ),
    )
}

/// Probes `path` with `ffprobe`. Only a regular file (or a symlink to one) is probed: `ffprobe`
/// would wait on a FIFO for ever.
pub fn probe(path: &Path) -> Result<VideoInfo> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::invalid(
            path.display().to_string(),
            format!(
                "is not a regular file ({}); a video is read from a file",
                crate::io::file_kind(&meta)
            ),
        ));
    }
    if meta.len() == 0 {
        return Err(Error::invalid(
            path.display().to_string(),
            "is empty (0 bytes), not a video",
        ));
    }
    // One probe of every stream: the first video stream that is not a cover picture is the one
    // levelled (`ffmpeg`'s `V:0`), the others are the sound and the streams not carried.
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-show_entries"])
        .arg(
            "stream=codec_type,codec_name,width,height,r_frame_rate,avg_frame_rate,pix_fmt,\
             bits_per_raw_sample,sample_aspect_ratio,field_order,color_space,color_primaries,\
             color_transfer,color_range,time_base:stream_disposition=attached_pic:\
             stream_side_data=rotation:format=start_time",
        )
        .args(["-of", "json"])
        .arg(ff_path(path))
        .stdin(Stdio::null())
        .output()
        .map_err(|e| missing("ffprobe", e))?;
    let name = path.display().to_string();
    if !out.status.success() {
        return Err(Error::invalid(
            name,
            format!("is not a video ffprobe reads: {}", first_line(&out.stderr)),
        ));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| Error::invalid(&name, format!("ffprobe's answer is not JSON: {e}")))?;
    let all = v["streams"].as_array().map_or(&[][..], Vec::as_slice);
    let levelled = all
        .iter()
        .position(|s| s["codec_type"] == "video" && !is_cover(s))
        .ok_or_else(|| {
            Error::invalid(&name, "holds no video stream (a cover picture is not one)")
        })?;
    let s = &all[levelled];
    let dim = |k: &str| {
        s[k].as_u64()
            .filter(|&d| d > 0 && d <= crate::image::MAX_IMAGE_SIDE as u64)
            .map(|d| d as u32)
            .ok_or_else(|| Error::invalid(&name, format!("has no usable {k} ({})", s[k])))
    };
    let (width, height) = (dim("width")?, dim("height")?);
    let (r, avg) = (
        s["r_frame_rate"].as_str().unwrap_or("0/0"),
        s["avg_frame_rate"].as_str().unwrap_or("0/0"),
    );
    let (rate, fps) = frame_rate(r, avg).ok_or_else(|| {
        Error::invalid(
            &name,
            format!("has no usable frame rate (r_frame_rate {r}, avg_frame_rate {avg})"),
        )
    })?;
    let pix_fmt = s["pix_fmt"].as_str().unwrap_or("").to_string();
    let bits = s["bits_per_raw_sample"]
        .as_str()
        .and_then(|b| b.parse::<u32>().ok());
    let deep = bits.is_some_and(|b| b > 8) || deep_pix_fmt(&pix_fmt);
    let rotation = s["side_data_list"]
        .as_array()
        .and_then(|list| list.iter().find_map(|d| d["rotation"].as_f64()))
        .filter(|r| r.is_finite() && r.abs() <= 360.0)
        .map_or(0, |r| r.round() as i32);
    let sample_aspect = s["sample_aspect_ratio"].as_str().and_then(|r| {
        let (n, d) = r.split_once(':')?;
        let (n, d) = (n.parse::<u32>().ok()?, d.parse::<u32>().ok()?);
        (n > 0 && d > 0 && n != d).then_some((n, d))
    });
    let streams = other_streams(all, levelled);
    let tag = |k: &str| {
        s[k].as_str()
            .filter(|v| !v.is_empty() && *v != "unknown" && *v != "unspecified")
            .map(str::to_string)
    };
    Ok(VideoInfo {
        width,
        height,
        fps,
        rate,
        deep,
        pix_fmt,
        rotation,
        audio: streams.audio,
        dropped: streams.dropped,
        sample_aspect,
        colour: ColourTags {
            space: tag("color_space"),
            primaries: tag("color_primaries"),
            transfer: tag("color_transfer"),
            range: tag("color_range").filter(|r| r == "tv" || r == "pc"),
        },
        interlaced: tag("field_order").filter(|f| ["tt", "bb", "tb", "bt"].contains(&f.as_str())),
        time_base: s["time_base"].as_str().map(str::to_string),
        start_time: v["format"]["start_time"].as_str().map(str::to_string),
    })
}

/// Frames at the end of a stream, in presentation order, among which a cut in decode order leaves
/// holes: the frames a decoder holds back to reorder (H.264 and HEVC allow 16).
const REORDER_WINDOW: usize = 16;

/// The presentation times of the video stream's packets in decode order (the file's), in its time
/// base; `None` where `ffprobe` cannot list them.
fn packet_times(path: &Path) -> Option<Vec<i64>> {
    let out = ffprobe_csv(path, "V:0", "packet=pts").ok()?;
    if !out.status.success() {
        return None;
    }
    Some(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.trim().trim_end_matches(',').parse().ok())
            .collect(),
    )
}

/// The frames decoding at `rate` gives up to and including the last frame: the slot of the
/// latest presentation time in `pts` (ticks of the stream's time base), counted from the file's
/// start time as `ffmpeg` counts (the stream may start later: its first frame is repeated from
/// 0), plus one. Rounded to the nearest slot, as the `fps` filter rounds. `None` where the time
/// base, the start time or the rate cannot be read, or a time is negative.
///
/// The `fps` filter ends the constant-rate frames at the stream's end time, which is the last
/// frame's time plus its duration, or only its time where the container gives no duration (a
/// variable-rate MP4 with a 1/90000 time base, as phones write): the last frame, whose slot
/// lies a fraction of a frame after its time, was then dropped without a word. So decoding pads
/// the end and stops at this count ([`decode_filters`]).
fn frames_through_last(info: &VideoInfo, pts: &[i64]) -> Option<usize> {
    let ratio = |text: &str| -> Option<(i128, i128)> {
        let (a, b) = text.split_once('/')?;
        let (a, b) = (
            a.trim().parse::<i128>().ok()?,
            b.trim().parse::<i128>().ok()?,
        );
        (a > 0 && b > 0).then_some((a, b))
    };
    let (tb_num, tb_den) = ratio(info.time_base.as_deref()?)?;
    let (r_num, r_den) = ratio(&info.rate)?;
    // The start time in microseconds (ffprobe prints it to six decimals), in ticks, rounded.
    let start_s: f64 = info.start_time.as_deref().unwrap_or("0").parse().ok()?;
    let start_us = (start_s * 1e6).round() as i128;
    let round = |n: i128, d: i128| (2 * n + d).div_euclid(2 * d);
    let start = round(start_us * tb_den, 1_000_000 * tb_num);
    let last = i128::from(*pts.iter().max()?) - start;
    if last < 0 || pts.iter().any(|&t| t < 0) {
        return None;
    }
    let slot = round(last * tb_num * r_num, tb_den * r_den);
    usize::try_from(slot + 1).ok()
}

/// Frames missing among the last [`REORDER_WINDOW`] of a video stream (fewer in a short one), from
/// the presentation times `decoded` of its packets in decode order (the file's,
/// [`packet_times`]), where its frames come at one steady interval everywhere else and only
/// anchors are shown after the hole (0 where none are, or the stream is not steady). A recording
/// cut off in decode order (a transport stream cut at a packet's boundary, which no layer checks:
/// `ffmpeg` says nothing) ends with frames shown after frames that never arrived; the constant
/// rate of decoding fills such a hole with a copy of the frame before it, a frame levelled from no
/// picture. A steady stream with a gap among its last frames and nowhere else is such a cut.
/// A hole counts only where every frame shown after it arrived as an
/// anchor, a frame shown later than every frame decoded before it: a cut in decode order leaves
/// the B-frames between the last anchors missing, while a frame a variable-rate recording skipped
/// has B-frames shown after it (or, in a stream without B-frames, every frame is an anchor and a
/// cut loses only the end, no hole: nothing is said of a hole there).
fn missing_at_the_end(decoded: &[i64]) -> usize {
    // Each frame's time and whether it arrived as an anchor, in presentation order.
    let mut latest = i64::MIN;
    let mut frames: Vec<(i64, bool)> = decoded
        .iter()
        .map(|&t| {
            let anchor = t > latest;
            latest = latest.max(t);
            (t, anchor)
        })
        .collect();
    if frames.iter().all(|f| f.1) {
        return 0;
    }
    frames.sort_unstable();
    let steps: Vec<i64> = frames.windows(2).map(|w| w[1].0 - w[0].0).collect();
    // The tail, and before it at least STEADY_STEPS steps that show the stream's interval.
    const STEADY_STEPS: usize = 8;
    let tail = REORDER_WINDOW.min(steps.len().saturating_sub(STEADY_STEPS));
    if tail == 0 {
        return 0;
    }
    let body = &steps[..steps.len() - tail];
    let mut sorted = body.to_vec();
    sorted.sort_unstable();
    let step = sorted[sorted.len() / 2];
    // One tick either way: a rate such as 30000/1001 in a millisecond time base alternates.
    let tolerance = (step / 100).max(1);
    if step <= 0 || body.iter().any(|s| (s - step).abs() > tolerance) {
        return 0;
    }
    // Whether every frame from index k on arrived as an anchor.
    let mut anchors_after = vec![true; frames.len() + 1];
    for k in (0..frames.len()).rev() {
        anchors_after[k] = anchors_after[k + 1] && frames[k].1;
    }
    (steps.len() - tail..steps.len())
        .filter(|&k| anchors_after[k + 1])
        .map(|k| {
            let missing = (steps[k] + step / 2) / step - 1;
            usize::try_from(missing).unwrap_or(0)
        })
        .sum()
}

/// `ffprobe`'s `entries` of the streams `select` names in `path`, one line a value (CSV without
/// the section's name).
fn ffprobe_csv(path: &Path, select: &str, entries: &str) -> std::io::Result<std::process::Output> {
    Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            select,
            "-show_entries",
            entries,
        ])
        .args(["-of", "csv=p=0"])
        .arg(ff_path(path))
        .stdin(Stdio::null())
        .output()
}

/// How many audio streams `path` holds (0 where `ffprobe` cannot say).
fn audio_streams(path: &Path) -> usize {
    let Ok(out) = ffprobe_csv(path, "a", "stream=index") else {
        return 0;
    };
    // (An MPEG-TS lists its streams twice, once within their program.)
    let text = String::from_utf8_lossy(&out.stdout);
    let indices: std::collections::BTreeSet<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    if out.status.success() {
        indices.len()
    } else {
        0
    }
}

/// What a video file holds besides the stream levelled: its sound and the streams a levelled
/// video does not carry ([`VideoInfo::dropped`]).
#[derive(Debug, Default)]
struct OtherStreams {
    /// The codec of the first audio stream.
    audio: Option<String>,
    /// The streams not carried, as their kind and codec.
    dropped: Vec<String>,
}

/// [`OtherStreams`] of `ffprobe`'s list of a file's streams besides the one levelled (at
/// `levelled`): every audio stream is carried.
fn other_streams(streams: &[serde_json::Value], levelled: usize) -> OtherStreams {
    let mut out = OtherStreams::default();
    for (i, s) in streams.iter().enumerate() {
        let kind = s["codec_type"].as_str().unwrap_or("unknown");
        let codec = s["codec_name"].as_str().unwrap_or("unknown codec");
        match kind {
            _ if i == levelled => {}
            "audio" => {
                out.audio.get_or_insert_with(|| codec.to_string());
            }
            "video" if is_cover(s) => out
                .dropped
                .push(format!("video ({codec}, a cover picture)")),
            _ => out.dropped.push(format!("{kind} ({codec})")),
        }
    }
    out
}

/// Whether `ffprobe`'s entry of a stream marks it as a cover picture (`attached_pic`).
fn is_cover(stream: &serde_json::Value) -> bool {
    stream["disposition"]["attached_pic"].as_i64() == Some(1)
}

/// An `r_frame_rate` over this is a timebase's tick rather than a frame rate...
pub const TIMEBASE_RATE_ABOVE: f64 = 210.0;
/// ... where the average rate is under this (`ffmpeg`'s `av_guess_frame_rate`).
pub const AVERAGE_RATE_BELOW: f64 = 70.0;

/// Frames per second of a stream from `ffprobe`'s `r_frame_rate` and `avg_frame_rate`
/// (`30000/1001`, `25/1`, `0/0`), as the rate to decode at and its value: `r_frame_rate`, unless it
/// is a timebase's tick (over [`TIMEBASE_RATE_ABOVE`]) and the average is a plausible frame rate
/// (under [`AVERAGE_RATE_BELOW`]). `None` where neither is a positive finite rate.
pub fn frame_rate(r_frame_rate: &str, avg_frame_rate: &str) -> Option<(String, f64)> {
    let parse = |rate: &str| {
        let value = match rate.split_once('/') {
            Some((a, b)) => a.trim().parse::<f64>().ok()? / b.trim().parse::<f64>().ok()?,
            None => rate.trim().parse().ok()?,
        };
        (value.is_finite() && value > 0.0).then(|| (rate.trim().to_string(), value))
    };
    match (parse(r_frame_rate), parse(avg_frame_rate)) {
        (Some((_, r)), Some(avg)) if r > TIMEBASE_RATE_ABOVE && avg.1 < AVERAGE_RATE_BELOW => {
            Some(avg)
        }
        (Some(r), _) => Some(r),
        (None, avg) => avg,
    }
}

/// Pixel formats of more than 8 bits a sample (`yuv420p10le`, `rgb48be`, `gray16le`, ...).
fn deep_pix_fmt(f: &str) -> bool {
    [
        "p10", "p12", "p14", "p16", "48", "64", "16le", "16be", "10le", "12le",
    ]
    .iter()
    .any(|k| f.contains(k))
}

fn first_line(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes)
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .map_or_else(|| "no message".to_string(), tidy)
}

/// An `ffmpeg` line without its context's address: `[h264 @ 0x55d1c0] error while decoding` reads
/// `h264: error while decoding`.
fn tidy(line: &str) -> String {
    let parts = line
        .strip_prefix('[')
        .and_then(|rest| rest.split_once("] "))
        .and_then(|(context, text)| Some((context.split_once(" @ 0x")?.0, text)));
    match parts {
        Some((component, text)) => format!("{component}: {}", text.trim()),
        None => line.trim().to_string(),
    }
}

fn raw_pix_fmt(format: PixelFormat) -> &'static str {
    if format == PixelFormat::Rgb16 {
        "rgb48le"
    } else {
        "rgb24"
    }
}

/// What `ffmpeg` says at warning level when it passes damaged data on (a demuxer's "Packet
/// corrupt", its "corrupt input packet", a decoder's "corrupt decoded frame": the frame was
/// concealed and is delivered as if whole). Measured on a transport stream with 200 bytes
/// overwritten: where only the packet was flagged, 19 of its 20 frames decoded differently from
/// the sound file's. Other warnings (a guessed channel layout, timestamps put in order) are not
/// about the picture.
const DAMAGE_WARNINGS: [&str; 1] = ["corrupt"];

/// What a message of a packet flagged corrupt adds: transport streams joined byte for byte (`cat
/// a.ts b.ts`) flag the packet at each join, their frames whole, and the concat demuxer's remux
/// joins them cleanly.
const JOINED_STREAM_HINT: &str = "; a transport stream joined end to end from separate recordings \
     (`cat a.ts b.ts`) has its packet at each join flagged so: join them with ffmpeg's concat \
     demuxer instead (`ffmpeg -f concat -safe 0 -i list.txt -c copy joined.ts`)";

/// The level tags `ffmpeg` writes at `-v level+warning`: a message of one of the first four stops
/// a video; one of the last only where it names damage ([`DAMAGE_WARNINGS`]).
const ERROR_LEVELS: [&str; 4] = ["[error] ", "[fatal] ", "[panic] ", "[quiet] "];
const WARNING_LEVEL: &str = "[warning] ";

/// `line` of an `ffmpeg` at `-v level+warning` without its level tag, where it reports an error,
/// or damage at warning level; `None` for other warnings, blank lines and ffmpeg's note that a
/// message repeated. Another line without a tag (a message before logging was set up) counts as an
/// error.
fn reports_damage(line: &str) -> Option<String> {
    let line = line.trim();
    // ffmpeg folds a message repeated into "Last message repeated N times", untagged: the message
    // itself was judged when it came.
    if line.is_empty() || line.starts_with("Last message repeated") {
        return None;
    }
    let untag = |tag: &str| {
        line.find(tag)
            .map(|at| format!("{}{}", &line[..at], &line[at + tag.len()..]))
    };
    if let Some(text) = untag(WARNING_LEVEL) {
        let lower = text.to_ascii_lowercase();
        return DAMAGE_WARNINGS
            .iter()
            .any(|w| lower.contains(w))
            .then_some(text);
    }
    Some(
        ERROR_LEVELS
            .iter()
            .find_map(|t| untag(t))
            .unwrap_or_else(|| line.to_string()),
    )
}

/// How much of an `ffmpeg`'s standard error is kept for its message.
const DIAGNOSTICS_KEPT: usize = 64 << 10;

/// An `ffmpeg`'s standard error, read to its end on a thread of its own and its first
/// [`DIAGNOSTICS_KEPT`] bytes kept. Left in its pipe, a damaged video's stream of decoder errors
/// filled the pipe while plumbline waited for frames, and both waited for ever.
struct Diagnostics {
    kept: Arc<Mutex<Vec<u8>>>,
    thread: Option<JoinHandle<()>>,
}

impl Diagnostics {
    /// Starts reading `child`'s standard error (nothing to read if it was not piped).
    fn drain(child: &mut Child) -> Self {
        let kept = Arc::new(Mutex::new(Vec::new()));
        let thread = child.stderr.take().map(|mut pipe| {
            let kept = Arc::clone(&kept);
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                loop {
                    match pipe.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => {
                            if let Ok(mut k) = kept.lock() {
                                let room = DIAGNOSTICS_KEPT.saturating_sub(k.len());
                                k.extend_from_slice(&buf[..n.min(room)]);
                            }
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(_) => break,
                    }
                }
            })
        });
        Diagnostics { kept, thread }
    }

    /// The first whole line written so far that reports an error, or damage at warning level
    /// ([`reports_damage`]), its level tag removed. A line still being written is not judged:
    /// `ffmpeg` writes a message's `[avi @ 0x...]` prefix and its text apart, and the prefix alone,
    /// read between the two, was given as the message.
    fn message(&self) -> Option<String> {
        self.first_message(false)
    }

    /// Waits for the pipe to close (the child has exited), then gives the first line (the last
    /// one too, ended or not).
    fn finish(&mut self) -> Option<String> {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.first_message(true)
    }

    /// [`Diagnostics::message`] of the lines kept, the unended last one too where `ended`.
    fn first_message(&self, ended: bool) -> Option<String> {
        let kept = self.kept.lock().ok()?;
        let whole = match kept.iter().rposition(|&b| b == b'\n') {
            _ if ended => &kept[..],
            Some(end) => &kept[..end],
            None => &[],
        };
        String::from_utf8_lossy(whole)
            .lines()
            .map(str::trim)
            .find_map(reports_damage)
            .map(|l| tidy(&l))
    }
}

/// The pids of the `ffmpeg` processes this process runs (decoders, encoders, remuxes), so that a
/// run stopped by a signal stops them too ([`stop_running`]). Left running after the tool exits, an
/// encoder would go on writing, and recreate the temporary that the signal handler removed.
fn running() -> MutexGuard<'static, Vec<u32>> {
    static RUNNING: OnceLock<Mutex<Vec<u32>>> = OnceLock::new();
    RUNNING
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|p| p.into_inner())
}

/// A child's place in [`running`], left when this is dropped (after the child was waited for).
struct Tracked(u32);

impl Tracked {
    fn of(child: &Child) -> Self {
        running().push(child.id());
        Tracked(child.id())
    }
}

impl Drop for Tracked {
    fn drop(&mut self) {
        running().retain(|&p| p != self.0);
    }
}

/// Kills every `ffmpeg` this process runs and waits for each to be gone: for a signal handler,
/// before it removes the run's temporaries and exits. Returns how many it stopped.
pub fn stop_running() -> usize {
    let pids = running().clone();
    #[cfg(target_os = "linux")]
    for &pid in &pids {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            continue;
        };
        // SAFETY: plain system calls on a child's pid; `waitpid` fails harmlessly (ECHILD) where
        // the thread that owns the child reaped it first.
        unsafe {
            libc::kill(pid, libc::SIGKILL);
            libc::waitpid(pid, std::ptr::null_mut(), 0);
        }
    }
    pids.len()
}

/// Runs `cmd` to its end as [`Command::output`] does, tracked in [`running`] meanwhile.
fn output_tracked(cmd: &mut Command) -> std::io::Result<std::process::Output> {
    let child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn()?;
    let _tracked = Tracked::of(&child);
    child.wait_with_output()
}

/// Frames of a video, decoded by `ffmpeg` into a pipe, one at a time. Any error the decoder writes
/// (silent on a sound video), and any warning of damage (`DAMAGE_WARNINGS`), is taken as damaged
/// data and stops the video with it: `ffmpeg` conceals a damaged frame (smeared or grey blocks) and
/// goes on, and a concealed frame is never levelled as if it were whole.
pub struct VideoReader {
    child: Child,
    _tracked: Tracked,
    diagnostics: Diagnostics,
    stdout: BufReader<ChildStdout>,
    info: VideoInfo,
    path: PathBuf,
    index: usize,
}

impl VideoReader {
    /// Starts decoding `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let info = probe(path)?;
        let pts = packet_times(path);
        let lost = pts.as_deref().map_or(0, missing_at_the_end);
        let frames = pts.as_deref().and_then(|p| frames_through_last(&info, p));
        if lost > 0 {
            return Err(Error::invalid(
                path.display().to_string(),
                format!(
                    "is cut off: {lost} frame(s) or more among its last {REORDER_WINDOW} never arrived \
                     (a recording stopped mid-write, or a file copied short); levelled, they would \
                     be copies of the frames before them: cut the video before its damaged end"
                ),
            ));
        }
        // Decoding stops at the last frame's slot where it is known (the end is padded).
        let limit: Vec<String> = frames
            .map(|n| vec!["-frames:v".to_string(), n.to_string()])
            .unwrap_or_default();
        let mut child = Command::new("ffmpeg")
            // Frames as stored, the size probed (see the module docs).
            .args(["-v", "level+warning", "-nostdin", "-noautorotate", "-i"])
            .arg(ff_path(path))
            .args(["-map", "0:V:0", "-vf"])
            .arg(decode_filters(&info, frames.is_some()))
            .args(&limit)
            .args(["-f", "rawvideo", "-pix_fmt"])
            .arg(raw_pix_fmt(info.format()))
            .arg("-")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| missing("ffmpeg", e))?;
        let stdout = child
            .stdout
            .take()
            .ok_or_else(|| Error::invalid("ffmpeg", "gave no output pipe"))?;
        let diagnostics = Diagnostics::drain(&mut child);
        Ok(VideoReader {
            _tracked: Tracked::of(&child),
            child,
            diagnostics,
            stdout: BufReader::with_capacity(1 << 20, stdout),
            info,
            path: path.to_path_buf(),
            index: 0,
        })
    }

    /// What the video holds.
    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    /// The next frame, `None` at the end; a frame cut short, or `ffmpeg` failing, is an error
    /// naming the frame.
    pub fn next_frame(&mut self) -> Result<Option<Image>> {
        let mut img = Image::new(self.info.width, self.info.height, self.info.format());
        let mut filled = 0;
        while filled < img.data.len() {
            match self.stdout.read(&mut img.data[filled..]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::io(&self.path, e)),
            }
        }
        let name = self.path.display().to_string();
        if filled == img.data.len() {
            if let Some(line) = self.diagnostics.message() {
                return Err(damaged(name, self.index, &line, &self.info));
            }
            self.index += 1;
            return Ok(Some(img));
        }
        // The end: ffmpeg must have finished cleanly and silently, and no frame may be cut short.
        let status = self.child.wait().map_err(|e| Error::io(&self.path, e))?;
        let message = self.diagnostics.finish();
        if !status.success() {
            return Err(match message {
                Some(line) if is_size_change(&line) => damaged(name, self.index, &line, &self.info),
                message => Error::invalid(
                    name,
                    format!(
                        "frame {}: ffmpeg failed decoding it: {}",
                        self.index,
                        message.as_deref().unwrap_or("no message")
                    ),
                ),
            });
        }
        if let Some(line) = message {
            return Err(damaged(name, self.index, &line, &self.info));
        }
        if filled > 0 {
            return Err(Error::invalid(
                name,
                format!(
                    "frame {} is cut short ({filled} of {} bytes)",
                    self.index,
                    img.data.len()
                ),
            ));
        }
        Ok(None)
    }
}

/// The filter chain frames are decoded through: an interlaced stream's fields woven into whole
/// frames by `bwdif` (one frame a frame, each frame flagged interlaced; levelling two fields
/// captured 1/50 s apart as one picture would smear every moving edge and turn the combs), the
/// constant rate of the module docs, and [`SIZE_CHECK`]: a `crop` to the whole frame that fails
/// `ffmpeg`'s filters where a frame is not the size probed. `ffmpeg` otherwise rescales every frame
/// after a mid-stream change of size (concatenated clips, a broadcast capture) to the first frame's
/// size, and a 16:9 frame squeezed into 4:3 would be levelled as a picture of a different scene.
///
/// With `padded` (the frame count through the last frame is known and decoding stops there:
/// [`frames_through_last`]), the last frame is held [`END_PAD_FRAMES`] frames longer (`tpad`), so
/// that the `fps` filter gives the last frame its slot whatever the stream's end time says.
fn decode_filters(info: &VideoInfo, padded: bool) -> String {
    let (w, h) = (info.width, info.height);
    let deinterlace = if info.interlaced.is_some() {
        "bwdif=mode=send_frame:parity=auto:deint=interlaced,"
    } else {
        ""
    };
    let pad = if padded && info.fps > 0.0 {
        format!(
            "tpad=stop_mode=clone:stop_duration={:.6},",
            END_PAD_FRAMES / info.fps
        )
    } else {
        String::new()
    };
    format!(
        "{deinterlace}{pad}fps={},{SIZE_CHECK}=w='if(eq(iw,{w})*eq(ih,{h}),iw,0)':h=ih:x=0:y=0",
        info.rate
    )
}

/// Frames the last frame is held past its time before the constant-rate frames end (at least one
/// frame, which puts the end past the last frame's slot; the frames past it are not decoded).
const END_PAD_FRAMES: f64 = 2.0;

/// The name `ffmpeg` gives the frame-size check of [`decode_filters`] in its messages
/// (`Parsed_crop_2`).
const SIZE_CHECK: &str = "crop";

/// Whether `ffmpeg`'s message `line` is the frame-size check's ([`SIZE_CHECK`]) failing.
fn is_size_change(line: &str) -> bool {
    line.starts_with(&format!("Parsed_{SIZE_CHECK}_"))
}

/// The error of a video whose decoder reported `line` near frame `index`: damaged data, or a
/// frame not of the size probed ([`decode_filters`]).
fn damaged(name: String, index: usize, line: &str, info: &VideoInfo) -> Error {
    if is_size_change(line) {
        return Error::invalid(
            name,
            format!(
                "changes frame size near frame {index} (it starts {}x{}): plumbline levels a \
                 video of one frame size (one camera); cut it where the size changes",
                info.width, info.height
            ),
        );
    }
    // (A transport stream's own: the hint would mislead on a cut MP4 or AVI.)
    let transport = line.starts_with("mpegts") || line.contains("mpegts:");
    let joined = if transport
        && (line.contains("Packet corrupt") || line.contains("corrupt input packet"))
    {
        JOINED_STREAM_HINT
    } else {
        ""
    };
    Error::invalid(
        name,
        format!(
            "damaged at or after frame {index} (the demuxer reads ahead of the frames decoded): \
             ffmpeg reported `{line}` (it would conceal the damage; \
             plumbline levels only whole frames: repair or cut the video first{joined})"
        ),
    )
}

#[cfg(test)]
mod cut_tests {
    use super::{missing_at_the_end, REORDER_WINDOW};

    /// Presentation times `shown` (frame numbers) in an encoder's decode order with B-frames:
    /// each mini-GOP of four sends its anchor (the fourth) first, then the three B-frames, at
    /// 9000 ticks a frame (10 fps in MPEG-TS's 90 kHz).
    fn decode_order(shown: &[i64]) -> Vec<i64> {
        let mut out = Vec::new();
        for gop in shown.chunks(4) {
            if let Some((last, rest)) = gop.split_last() {
                out.push(*last);
                out.extend_from_slice(rest);
            }
        }
        out.iter().map(|f| 126_000 + 9000 * f).collect()
    }

    #[test]
    fn holes_before_the_last_anchors_of_a_steady_stream_are_a_cut() {
        let frames: Vec<i64> = (0..60).collect();
        let whole = decode_order(&frames);
        assert_eq!(missing_at_the_end(&whole), 0);
        // Cut in decode order just after an anchor: the B-frames shown before it never arrived.
        let cut = &whole[..whole
            .iter()
            .position(|&t| t == 126_000 + 9000 * 43)
            .expect("frame 43, an anchor")
            + 1];
        assert_eq!(missing_at_the_end(cut), 3);
        // A frame a variable-rate recording skipped near the end: B-frames are shown after it.
        let skipped: Vec<i64> = frames.iter().copied().filter(|&f| f != 52).collect();
        assert_eq!(missing_at_the_end(&decode_order(&skipped)), 0);
        // Without B-frames every frame is an anchor: a hole is a skipped frame, never a cut.
        let plain: Vec<i64> = skipped.iter().map(|f| 126_000 + 9000 * f).collect();
        assert_eq!(missing_at_the_end(&plain), 0);
        // A gap elsewhere: not a steady stream, nothing said.
        let mut vfr: Vec<i64> = frames
            .iter()
            .copied()
            .filter(|f| !(10..15).contains(f))
            .collect();
        vfr.truncate(36);
        let mut vfr = decode_order(&vfr);
        vfr.truncate(vfr.len() - 3);
        assert_eq!(missing_at_the_end(&vfr), 0);
        // 29.97 fps in a millisecond time base (33 and 34 ms steps) is steady.
        let ntsc: Vec<i64> = (0..90).map(|k| k * 1001 / 30).collect();
        assert_eq!(missing_at_the_end(&ntsc), 0);
        // A short stream: its steady part is shorter, its end still told.
        let short = decode_order(&frames[..28]);
        assert_eq!(missing_at_the_end(&short[..short.len() - 3]), 3);
        // Too short to tell.
        let few = decode_order(&frames[..12]);
        assert_eq!(missing_at_the_end(&few[..few.len() - 3]), 0);
        assert_eq!(REORDER_WINDOW, 16);
    }
}

#[cfg(test)]
mod diagnostics_tests {
    use super::reports_damage;

    /// A message is judged once its line ends (mid-run): `ffmpeg` writes its prefix apart.
    #[test]
    fn a_line_still_being_written_is_not_the_message() {
        let kept = std::sync::Arc::new(std::sync::Mutex::new(b"[avi @ 0x55] ".to_vec()));
        let mut d = super::Diagnostics {
            kept: std::sync::Arc::clone(&kept),
            thread: None,
        };
        assert_eq!(d.message(), None);
        kept.lock()
            .expect("lock")
            .extend_from_slice(b"[error] Packet corrupt (stream = 0, dts = 135).\n[mp4 @ 0x");
        let whole = Some("avi: Packet corrupt (stream = 0, dts = 135).".to_string());
        assert_eq!(d.message(), whole);
        // At the end, an unended last line counts too.
        kept.lock().expect("lock").clear();
        kept.lock()
            .expect("lock")
            .extend_from_slice(b"[avi @ 0x55] [error] cut");
        assert_eq!(d.message(), None);
        assert_eq!(d.finish(), Some("avi: cut".to_string()));
    }

    /// What stops a video among `ffmpeg`'s lines at `-v level+warning`: errors and warnings of
    /// corrupt data, not other warnings nor the note that a warning repeated (a sound video whose
    /// demuxer warns on every packet would have been refused by that note).
    #[test]
    fn errors_and_corrupt_data_stop_a_video_other_warnings_do_not() {
        let tidy = |l: &str| reports_damage(l).map(|t| super::tidy(&t));
        assert_eq!(
            tidy("[h264 @ 0x55d] [error] error while decoding MB 28 19"),
            Some("h264: error while decoding MB 28 19".to_string())
        );
        assert_eq!(
            tidy("[mpegts @ 0x55d] [warning] Packet corrupt (stream = 0, dts = 207000)."),
            Some("mpegts: Packet corrupt (stream = 0, dts = 207000).".to_string())
        );
        assert!(tidy("[warning] in.mp4: corrupt decoded frame in stream 0").is_some());
        assert_eq!(
            tidy("[mov,mp4,m4a @ 0x55d] [warning] stream 2, timescale not set"),
            None
        );
        assert_eq!(tidy("    Last message repeated 3 times"), None);
        assert_eq!(tidy("Last message repeated 1 times"), None);
        assert_eq!(tidy(""), None);
        assert!(tidy("something said before logging was set up").is_some());
    }
}

impl Drop for VideoReader {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A video being written by `ffmpeg` from frames piped to it, to a temporary beside the output that
/// [`VideoWriter::finish`] renames over it.
pub struct VideoWriter {
    child: Child,
    _tracked: Tracked,
    diagnostics: Diagnostics,
    stdin: Option<ChildStdin>,
    temporary: Option<crate::io::Temporary>,
    size: (u32, u32),
    format: PixelFormat,
    path: PathBuf,
    /// The container's muxer.
    muxer: &'static str,
    /// The display rotation to tag the finished video with (degrees in 1..360; 0 none).
    turn: i32,
    /// The video whose sound the finished one is to carry.
    audio_of: Option<PathBuf>,
}

impl VideoWriter {
    /// Starts `ffmpeg` writing `path` (its container from the extension, [`VIDEO_EXTENSIONS`]) at
    /// `rate` frames per second (`ffmpeg`'s form, e.g. `30000/1001`), frames of `size` and `format`
    /// (RGB8 or RGB16).
    pub fn create(path: &Path, rate: &str, size: (u32, u32), format: PixelFormat) -> Result<Self> {
        Self::create_rotated(path, rate, size, format, 0)
    }

    /// As [`VideoWriter::create`], and tags the video with a display rotation of `rotation`
    /// degrees (a [`VideoInfo::rotation`]; 0 tags nothing). Only MP4 and MOV hold one; other
    /// containers are written without it.
    pub fn create_rotated(
        path: &Path,
        rate: &str,
        size: (u32, u32),
        format: PixelFormat,
        rotation: i32,
    ) -> Result<Self> {
        Self::spawn(
            path,
            rate,
            size,
            format,
            rotation,
            None,
            &ColourTags::default(),
        )
    }

    /// As [`VideoWriter::create_rotated`] with `like`'s rate and rotation, and its sample aspect
    /// ratio and colour ([`ColourTags`]: an MP4, MOV or MPEG-TS is converted to YUV with the
    /// input's matrix and range and tagged as the input was; other containers get the aspect
    /// ratio only): frames of `size` and `format` levelled from the video `like` describes.
    pub fn create_like(
        path: &Path,
        like: &VideoInfo,
        size: (u32, u32),
        format: PixelFormat,
    ) -> Result<Self> {
        Self::spawn(
            path,
            &like.rate,
            size,
            format,
            like.rotation,
            like.sample_aspect,
            &like.colour,
        )
    }

    fn spawn(
        path: &Path,
        rate: &str,
        size: (u32, u32),
        format: PixelFormat,
        rotation: i32,
        sample_aspect: Option<(u32, u32)>,
        colour: &ColourTags,
    ) -> Result<Self> {
        let muxer = muxer_for(path).ok_or_else(|| {
            let names: Vec<&str> = VIDEO_EXTENSIONS.iter().map(|(e, _)| *e).collect();
            Error::invalid(
                path.display().to_string(),
                format!(
                    "is not a video file name plumbline writes ({})",
                    names.join(", ")
                ),
            )
        })?;
        if !matches!(format, PixelFormat::Rgb8 | PixelFormat::Rgb16) {
            return Err(Error::invalid(
                path.display().to_string(),
                format!("video frames must be RGB8 or RGB16, got {}", format.name()),
            ));
        }
        if muxer == "mpeg" && !mpeg1_rate(rate) {
            return Err(Error::invalid(
                path.display().to_string(),
                format!(
                    "is MPEG-1 video, which has no frame rate of {rate} (it takes 24000/1001, 24, \
                     25, 30000/1001, 30, 50, 60000/1001 and 60): write .mp4, .mkv or .ts"
                ),
            ));
        }
        let temporary = crate::io::Temporary::beside(path)?;
        let mut cmd = Command::new("ffmpeg");
        cmd.args([
            "-v", "error", "-nostdin", "-y", "-f", "rawvideo", "-pix_fmt",
        ])
        .arg(raw_pix_fmt(format))
        .args([
            "-s",
            &format!("{}x{}", size.0, size.1),
            "-r",
            rate,
            "-i",
            "-",
        ]);
        let mut filters = Vec::new();
        let codec = match muxer {
            // H.264 (MPEG-TS would take MPEG-2 by default, Matroska 4:4:4), in the chroma players
            // expect.
            "mp4" | "mov" | "mpegts" | "matroska" => Some(("libx264", mp4_pix_fmt(size, format))),
            // VP9 in 4:2:0 (profiles 0 and 2, what browsers and hardware decode; from RGB ffmpeg
            // chose 4:4:4 RGB, profiles 1 and 3, which most do not), at constant quality.
            "webm" => {
                cmd.args(["-crf", VP9_CRF, "-b:v", "0", "-row-mt", "1"]);
                Some(("libvpx-vp9", vp9_pix_fmt(format)))
            }
            _ => None,
        };
        if let Some((encoder, pix_fmt)) = codec {
            cmd.args(["-c:v", encoder, "-pix_fmt", pix_fmt]);
            // Back to YUV with the input's matrix and range (swscale would take BT.601 and limited
            // range, and an HD input's BT.709 colours would shift), tagged as the input was.
            if let Some(matrix) = colour.scale_matrix() {
                let range = colour.range.as_deref().unwrap_or("tv");
                filters.push(format!(
                    "scale=out_color_matrix={matrix}:out_range={range},format={pix_fmt}"
                ));
                cmd.args(["-color_range", range]);
                if let Some(space) = &colour.space {
                    cmd.args(["-colorspace", space.as_str()]);
                }
            }
            // Primaries and transfer describe the RGB samples, which levelling keeps as they are.
            for (flag, value) in [
                ("-color_primaries", &colour.primaries),
                ("-color_trc", &colour.transfer),
            ] {
                if let Some(v) = value {
                    cmd.args([flag, v.as_str()]);
                }
            }
        }
        if let Some((n, d)) = sample_aspect {
            filters.push(format!("setsar={n}/{d}"));
        }
        if !filters.is_empty() {
            cmd.arg("-vf").arg(filters.join(","));
        }
        let turn = match muxer {
            "mp4" | "mov" => rotation.rem_euclid(360),
            _ => 0,
        };
        cmd.args(["-f", muxer])
            .args(muxer_options(path))
            .arg(ff_path(temporary.temp_path()));
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| missing("ffmpeg", e))?;
        let stdin = child.stdin.take();
        let diagnostics = Diagnostics::drain(&mut child);
        Ok(VideoWriter {
            _tracked: Tracked::of(&child),
            child,
            diagnostics,
            stdin,
            temporary: Some(temporary),
            size,
            format,
            path: path.to_path_buf(),
            muxer,
            turn,
            audio_of: None,
        })
    }

    /// Gives the finished video the sound of `source` (its audio streams, copied, or encoded anew
    /// in the container's own codec where it cannot hold theirs, e.g. AAC into WebM). Their
    /// timestamps are kept, as the frames keep theirs ([`VideoReader`]'s frame i at `i / fps`).
    pub fn keep_audio_of(&mut self, source: &Path) {
        self.audio_of = Some(source.to_path_buf());
    }

    /// Whether the audio stream `index` of `source` copies into this writer's container as it is:
    /// a second of it copied alone into a file beside the output holds one audio stream (a copy
    /// the muxer refuses fails; PCM into MPEG-TS becomes a data stream).
    fn copies_alone(&self, source: &Path, index: usize) -> bool {
        let Ok(trial) = crate::io::Temporary::beside(&self.path) else {
            return false;
        };
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-v", "error", "-nostdin", "-y", "-i"])
            .arg(ff_path(source))
            .args(["-map", &format!("0:a:{index}"), "-c", "copy", "-t", "1"])
            .args(["-f", self.muxer])
            .arg(ff_path(trial.temp_path()))
            .stdin(Stdio::null());
        output_tracked(&mut cmd).is_ok_and(|o| o.status.success())
            && audio_streams(trial.temp_path()) == 1
    }

    /// Appends a frame (its size and type must be the writer's).
    pub fn write(&mut self, frame: &Image) -> Result<()> {
        if (frame.width, frame.height) != self.size || frame.format != self.format {
            return Err(Error::invalid(
                self.path.display().to_string(),
                format!(
                    "a {}x{} {} frame does not fit a {}x{} {} video",
                    frame.width,
                    frame.height,
                    frame.format.name(),
                    self.size.0,
                    self.size.1,
                    self.format.name()
                ),
            ));
        }
        let stdin = self
            .stdin
            .as_mut()
            .ok_or_else(|| Error::invalid("ffmpeg", "its input is closed"))?;
        if let Err(e) = stdin.write_all(&frame.data) {
            let why = self.failure();
            return Err(Error::invalid(
                self.path.display().to_string(),
                format!("ffmpeg stopped taking frames ({e}): {why}"),
            ));
        }
        Ok(())
    }

    fn failure(&mut self) -> String {
        self.stdin = None;
        let _ = self.child.wait();
        self.diagnostics
            .finish()
            .unwrap_or_else(|| "no message".to_string())
    }

    /// Closes the pipe, waits for `ffmpeg` and renames the video into place (through a stream copy
    /// that adds the rotation and the sound, where it has them).
    pub fn finish(mut self) -> Result<()> {
        self.stdin = None;
        let status = self.child.wait().map_err(|e| Error::io(&self.path, e))?;
        if !status.success() {
            let why = self.failure();
            return Err(Error::invalid(
                self.path.display().to_string(),
                format!("ffmpeg failed writing it: {why}"),
            ));
        }
        let Some(encoded) = self.temporary.take() else {
            return Ok(());
        };
        if self.turn == 0 && self.audio_of.is_none() {
            return encoded.commit();
        }
        let finished = crate::io::Temporary::beside(&self.path)?;
        let remux = |copied: &[bool]| {
            let mut cmd = Command::new("ffmpeg");
            cmd.args(["-v", "error", "-nostdin", "-y", "-i"])
                .arg(ff_path(encoded.temp_path()));
            if let Some(source) = &self.audio_of {
                cmd.arg("-i")
                    .arg(ff_path(source))
                    .args(["-map", "0:v", "-map", "1:a"]);
            }
            cmd.args(["-c:v", "copy"]);
            // Each audio stream copied or, named by none, encoded in the container's codec.
            if copied.iter().all(|&c| c) {
                cmd.args(["-c:a", "copy"]);
            } else {
                for (i, _) in copied.iter().enumerate().filter(|(_, &c)| c) {
                    cmd.arg(format!("-c:a:{i}")).arg("copy");
                }
            }
            if self.turn != 0 {
                cmd.arg("-metadata:s:v:0")
                    .arg(format!("rotate={}", self.turn));
            }
            cmd.args(["-f", self.muxer])
                .args(muxer_options(&self.path))
                .arg(ff_path(finished.temp_path()))
                .stdin(Stdio::null());
            output_tracked(&mut cmd).map_err(|e| missing("ffmpeg", e))
        };
        // A copy the container cannot hold fails, or (PCM into MPEG-TS) turns the sound into a
        // data stream: then the streams it cannot hold are encoded anew, each stream judged alone
        // (an AAC track beside a PCM one was encoded again, with a generation's loss, where one
        // verdict served all), and all of them where each copies alone but not together. Every
        // audio stream is counted (a PCM track second of two became a data stream unseen where
        // only the first was looked at).
        let tracks = self.audio_of.as_deref().map_or(0, audio_streams);
        let sounded = || audio_streams(finished.temp_path()) >= tracks.max(1);
        let mut out = remux(&vec![true; tracks])?;
        if let (Some(source), false) = (&self.audio_of, out.status.success() && sounded()) {
            let mut copied: Vec<bool> = (0..tracks).map(|i| self.copies_alone(source, i)).collect();
            if copied.iter().all(|&c| c) {
                copied = vec![false; tracks.max(1)];
            }
            out = remux(&copied)?;
            if out.status.success() && !sounded() {
                return Err(Error::invalid(
                    self.path.display().to_string(),
                    "ffmpeg wrote no sound into it (the container takes none of its codecs)",
                ));
            }
        }
        if !out.status.success() {
            let what = match &self.audio_of {
                Some(source) => format!("adding the sound of {}", source.display()),
                None => "tagging its display rotation".to_string(),
            };
            return Err(Error::invalid(
                self.path.display().to_string(),
                format!("ffmpeg failed {what}: {}", first_line(&out.stderr)),
            ));
        }
        finished.commit()
    }
}

/// Whether `rate` (`ffmpeg`'s `n/d` or a whole number) is one of MPEG-1 video's frame rates.
fn mpeg1_rate(rate: &str) -> bool {
    const RATES: [(u64, u64); 8] = [
        (24000, 1001),
        (24, 1),
        (25, 1),
        (30000, 1001),
        (30, 1),
        (50, 1),
        (60000, 1001),
        (60, 1),
    ];
    let (n, d) = rate.split_once('/').unwrap_or((rate, "1"));
    let (Ok(n), Ok(d)) = (n.trim().parse::<u64>(), d.trim().parse::<u64>()) else {
        return false;
    };
    d > 0 && RATES.iter().any(|&(a, b)| n * b == a * d)
}

/// VP9's constant quality for WebM (`-crf` with `-b:v 0`; libvpx's default without it is a 256
/// kbit/s target, which blurs a 12 MP frame).
const VP9_CRF: &str = "30";

/// The pixel format a WebM of `format` is encoded in: VP9 4:2:0, 10 bits where the frames have 16
/// (VP9 takes odd sides in 4:2:0).
fn vp9_pix_fmt(format: PixelFormat) -> &'static str {
    if format == PixelFormat::Rgb16 {
        "yuv420p10le"
    } else {
        "yuv420p"
    }
}

/// The muxer's options for `path`: a `.m2ts` or `.mts` (Blu-ray's and AVCHD cameras' BDAV) gets
/// 192-byte packets, as `ffmpeg` writes them for a `.m2ts` by its name (the temporary written
/// first has another name, and plain 188-byte transport packets came out).
fn muxer_options(path: &Path) -> &'static [&'static str] {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("m2ts" | "mts") => &["-mpegts_m2ts_mode", "1"],
        _ => &[],
    }
}

/// The pixel format an MP4, MOV, MPEG-TS or Matroska of `size` and `format` is encoded in: 4:2:0, which players
/// expect, where both sides are even (it halves them), else 4:4:4 (`libx264` refuses 4:2:0 of an
/// odd side); 10 bits where the frames have 16.
fn mp4_pix_fmt(size: (u32, u32), format: PixelFormat) -> &'static str {
    let even = size.0 % 2 == 0 && size.1 % 2 == 0;
    match (even, format == PixelFormat::Rgb16) {
        (true, false) => "yuv420p",
        (true, true) => "yuv420p10le",
        (false, false) => "yuv444p",
        (false, true) => "yuv444p10le",
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if self.temporary.is_some() {
            self.stdin = None;
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{frame_rate, tidy};

    #[test]
    fn the_frame_rate_is_guessed_as_ffmpeg_guesses_it() {
        assert_eq!(
            frame_rate("30000/1001", "0/0").expect("rate").0,
            "30000/1001"
        );
        assert_eq!(
            frame_rate("25/1", "24/1").expect("rate"),
            ("25/1".to_string(), 25.0)
        );
        // A millisecond timebase's tick, with a plausible average: the average.
        assert_eq!(
            frame_rate("1000/1", "16000/533").expect("rate").0,
            "16000/533"
        );
        // A high-speed camera's true 240 fps (its average as high) stays.
        assert_eq!(frame_rate("240/1", "240/1").expect("rate").1, 240.0);
        assert_eq!(frame_rate("0/0", "30/1").expect("rate").1, 30.0);
        assert_eq!(frame_rate("0/0", "0/0"), None);
        assert_eq!(frame_rate("1/0", "nan"), None);
    }

    #[test]
    fn ffmpeg_lines_lose_their_context_address() {
        assert_eq!(
            tidy("[h264 @ 0x5592fd7f1340] error while decoding MB 28 19, bytestream -6"),
            "h264: error while decoding MB 28 19, bytestream -6"
        );
        assert_eq!(
            tidy("[mov,mp4,m4a,3gp,3g2,mj2 @ 0x55a7c0b62ac0] moov atom not found"),
            "mov,mp4,m4a,3gp,3g2,mj2: moov atom not found"
        );
        assert_eq!(tidy("  in.mp4: No such file  "), "in.mp4: No such file");
        assert_eq!(tidy("[not an address] text"), "[not an address] text");
    }
}
