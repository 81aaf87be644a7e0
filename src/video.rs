//! Video in and out through the system's `ffmpeg` and `ffprobe` (an ordinary runtime dependency:
//! frames travel as raw video through pipes, so nothing is linked): any container and codec they
//! read and write. The input is probed for its size, frame rate and sample depth; frames are decoded
//! to 8-bit RGB, or 16-bit RGB (`rgb48le`) where the source has more than 8 bits a sample; the output
//! keeps the frame rate, and is written to a temporary beside it and renamed when `ffmpeg` finished,
//! so it is whole or absent.
//!
//! Frame times are `index / fps` from the video's start (constant frame rate, the rate `ffprobe`
//! reports as `r_frame_rate`).
//!
//! Frames are decoded as stored (`-noautorotate`), never turned by the container's display rotation
//! (phones tag portrait video with one): the stored layout is the sensor's, fixed to the camera body
//! and its inclinometer, and it is the size `ffprobe` reports. (`ffmpeg` turns such frames for
//! display by default, which piped a 320x240 video as 240x320 frames into 320x240 buffers, scrambling
//! every row.) The rotation is read ([`VideoInfo::rotation`]) and written back onto the output
//! ([`VideoWriter::create_rotated`]), so players show the levelled video turned as they showed the
//! input.

use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use crate::error::{Error, Result};
use crate::image::{Image, PixelFormat};

/// File extensions read and written as video, and the `ffmpeg` muxer each is written with.
pub const VIDEO_EXTENSIONS: [(&str, &str); 9] = [
    ("mp4", "mp4"),
    ("m4v", "mp4"),
    ("mov", "mov"),
    ("mkv", "matroska"),
    ("webm", "webm"),
    ("avi", "avi"),
    ("ts", "mpegts"),
    ("mpg", "mpeg"),
    ("mpeg", "mpeg"),
];

/// Whether `path` names a video (by its extension).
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
    /// Frames per second (`r_frame_rate`).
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

/// Probes `path` with `ffprobe`.
pub fn probe(path: &Path) -> Result<VideoInfo> {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .arg("stream=width,height,r_frame_rate,pix_fmt,bits_per_raw_sample:stream_side_data=rotation")
        .args(["-of", "json"])
        .arg(path)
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
    let s = v["streams"]
        .get(0)
        .ok_or_else(|| Error::invalid(&name, "holds no video stream"))?;
    let dim = |k: &str| {
        s[k].as_u64()
            .filter(|&d| d > 0 && d <= crate::image::MAX_IMAGE_SIDE as u64)
            .map(|d| d as u32)
            .ok_or_else(|| Error::invalid(&name, format!("has no usable {k} ({})", s[k])))
    };
    let (width, height) = (dim("width")?, dim("height")?);
    let rate = s["r_frame_rate"].as_str().unwrap_or("0/0").to_string();
    let fps = match rate.split_once('/') {
        Some((a, b)) => a.parse::<f64>().unwrap_or(0.0) / b.parse::<f64>().unwrap_or(0.0),
        None => rate.parse().unwrap_or(0.0),
    };
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::invalid(
            &name,
            format!("has no usable frame rate ({rate})"),
        ));
    }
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
    Ok(VideoInfo {
        width,
        height,
        fps,
        rate,
        deep,
        pix_fmt,
        rotation,
    })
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
        .find(|l| !l.trim().is_empty())
        .unwrap_or("no message")
        .trim()
        .to_string()
}

fn raw_pix_fmt(format: PixelFormat) -> &'static str {
    if format == PixelFormat::Rgb16 {
        "rgb48le"
    } else {
        "rgb24"
    }
}

/// Frames of a video, decoded by `ffmpeg` into a pipe, one at a time.
pub struct VideoReader {
    child: Child,
    stdout: BufReader<ChildStdout>,
    info: VideoInfo,
    path: PathBuf,
    index: usize,
}

impl VideoReader {
    /// Starts decoding `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let info = probe(path)?;
        let mut child = Command::new("ffmpeg")
            // Frames as stored, the size probed (see the module docs).
            .args(["-v", "error", "-nostdin", "-noautorotate", "-i"])
            .arg(path)
            .args(["-map", "0:v:0", "-f", "rawvideo", "-pix_fmt"])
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
        Ok(VideoReader {
            child,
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
        if filled == img.data.len() {
            self.index += 1;
            return Ok(Some(img));
        }
        // The end: ffmpeg must have finished cleanly, and no frame may be cut short.
        let status = self.child.wait().map_err(|e| Error::io(&self.path, e))?;
        let mut err = Vec::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_end(&mut err);
        }
        let name = self.path.display().to_string();
        if !status.success() {
            return Err(Error::invalid(
                name,
                format!(
                    "frame {}: ffmpeg failed decoding it: {}",
                    self.index,
                    first_line(&err)
                ),
            ));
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
    stdin: Option<ChildStdin>,
    temporary: Option<crate::io::Temporary>,
    size: (u32, u32),
    format: PixelFormat,
    path: PathBuf,
    /// The display rotation to tag the finished video with (degrees in 1..360) and its muxer.
    rotate: Option<(i32, &'static str)>,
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
        let muxer = muxer_for(path).ok_or_else(|| {
            Error::invalid(
                path.display().to_string(),
                "is not a video file name (mp4, m4v, mov, mkv, webm, avi, ts, mpg)",
            )
        })?;
        if !matches!(format, PixelFormat::Rgb8 | PixelFormat::Rgb16) {
            return Err(Error::invalid(
                path.display().to_string(),
                format!("video frames must be RGB8 or RGB16, got {}", format.name()),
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
        if muxer == "mp4" || muxer == "mov" {
            // Players expect 4:2:0 in MP4; 16-bit sources keep 10 bits where the encoder can.
            let pix = if format == PixelFormat::Rgb16 {
                "yuv420p10le"
            } else {
                "yuv420p"
            };
            cmd.args(["-pix_fmt", pix]);
        }
        let turn = rotation.rem_euclid(360);
        let rotate = (turn != 0 && (muxer == "mp4" || muxer == "mov")).then_some((turn, muxer));
        cmd.args(["-f", muxer]).arg(temporary.temp_path());
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| missing("ffmpeg", e))?;
        let stdin = child.stdin.take();
        Ok(VideoWriter {
            child,
            stdin,
            temporary: Some(temporary),
            size,
            format,
            path: path.to_path_buf(),
            rotate,
        })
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
        let mut err = Vec::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_end(&mut err);
        }
        first_line(&err)
    }

    /// Closes the pipe, waits for `ffmpeg` and renames the video into place.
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
        match self.rotate {
            Some((turn, muxer)) => tag_rotation(&encoded, &self.path, turn, muxer),
            None => encoded.commit(),
        }
    }
}

/// Copies the encoded video `encoded` (a temporary beside `path`) into a second temporary with the
/// display rotation `turn` and renames that over `path`. `ffmpeg` writes the `rotate` tag as a
/// display matrix only when it copies a stream, not while it encodes one.
fn tag_rotation(encoded: &crate::io::Temporary, path: &Path, turn: i32, muxer: &str) -> Result<()> {
    let tagged = crate::io::Temporary::beside(path)?;
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y", "-i"])
        .arg(encoded.temp_path())
        .args(["-map", "0", "-c", "copy", "-metadata:s:v:0"])
        .arg(format!("rotate={turn}"))
        .args(["-f", muxer])
        .arg(tagged.temp_path())
        .stdin(Stdio::null())
        .output()
        .map_err(|e| missing("ffmpeg", e))?;
    if !out.status.success() {
        return Err(Error::invalid(
            path.display().to_string(),
            format!(
                "ffmpeg failed tagging its display rotation: {}",
                first_line(&out.stderr)
            ),
        ));
    }
    tagged.commit()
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
