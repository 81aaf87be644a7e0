//! The corrector: built once per camera and calibration, it levels frame after frame (Figure 4 of the
//! paper: reading -> alpha, `H_12` -> fused undistortion + levelling warp), on the GPU when one is
//! available, reusing its buffers and pipelines, or on the CPU twin.

use nalgebra::Matrix3;

use crate::backend::{Backend, BackendChoice};
use crate::error::{Error, Result};
use crate::geometry::{level, Camera, Reading};
use crate::image::{Image, ImageView, ImageViewMut};
use crate::warp::canvas::{plan_canvas, Canvas};
use crate::warp::{LensModel, WarpMap, Warper};

/// How a [`Corrector`] works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectorOptions {
    /// GPU, CPU, or GPU when available (used by [`Corrector::new`], which opens its own backend);
    /// with `Auto`, a frame the GPU cannot hold is levelled on the CPU instead of failing.
    pub backend: BackendChoice,
    /// Output canvas.
    pub canvas: Canvas,
    /// Heading rotation `alpha` in radians; `None` keeps the camera's heading (the contract's rule).
    pub alpha: Option<f64>,
    /// Largest frame [`correct_batch`] reads from a file, pixels: a header claiming more is refused
    /// before decoding (and so is one whose size is not the camera's). A canvas larger than the
    /// camera's frames (`--fit` of a tilted or wide-lens view) is refused over it too.
    pub max_pixels: u64,
}

impl Default for CorrectorOptions {
    fn default() -> Self {
        CorrectorOptions {
            backend: BackendChoice::default(),
            canvas: Canvas::default(),
            alpha: None,
            max_pixels: crate::image::DEFAULT_MAX_MEGAPIXELS * 1_000_000,
        }
    }
}

impl CorrectorOptions {
    /// Checks the settings, naming the bad one: `alpha`, when given, must be a finite angle within
    /// a turn either way (`|alpha| <= 2 pi`; more is a unit slip, degrees given as radians, or
    /// radians as degrees by a caller that converts twice); `max_pixels` must be above 0 (no frame
    /// could be read).
    pub fn validate(&self) -> Result<()> {
        if self.max_pixels == 0 {
            return Err(Error::setting(
                "max_pixels",
                "pixel budget must be > 0, got 0",
            ));
        }
        if let Some(alpha) = self.alpha {
            if !alpha.is_finite() || alpha.abs() > std::f64::consts::TAU {
                return Err(Error::setting(
                    "alpha",
                    format!(
                        "the heading rotation alpha must be a finite angle within a turn (±360°), \
                         got {}°",
                        alpha.to_degrees()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Refuses a camera its own checks refuse ([`Camera::validate`]) and an `R_ic` that is not a
/// rotation (to [`crate::io::ROTATION_TOLERANCE`], as a calibration file's is checked): values an
/// embedder built in memory, whose errors would otherwise surface later blaming a reading or a
/// homography.
fn check_mounting(camera: &Camera, r_ic: &Matrix3<f64>) -> Result<()> {
    camera.validate("camera")?;
    // No canvas of such a camera can be levelled (its frames are over the largest output, the fit
    // canvas larger still): refused here, not at every call.
    let pixels = u64::from(camera.width) * u64::from(camera.height);
    if pixels > crate::warp::MAX_OUTPUT_PIXELS {
        return Err(Error::invalid(
            "camera",
            format!(
                "its {}x{} frames ({pixels} pixels) are over the largest frame plumbline levels, \
                 {} pixels",
                camera.width,
                camera.height,
                crate::warp::MAX_OUTPUT_PIXELS
            ),
        ));
    }
    if let Some((err, det)) =
        crate::geometry::rotation::rotation_defect(r_ic, crate::io::ROTATION_TOLERANCE)
    {
        return Err(Error::invalid(
            "R_ic",
            format!("is not a rotation matrix (|R^T R - I| = {err:.2e}, det = {det:.4})"),
        ));
    }
    Ok(())
}

/// Levels frames from one camera with one calibration.
pub struct Corrector {
    camera: Camera,
    /// The camera's lens model as maps apply it, made once.
    lens: Option<LensModel>,
    r_ic: Matrix3<f64>,
    options: CorrectorOptions,
    warper: Warper,
    engine_name: String,
    fallback: Option<String>,
}

impl Corrector {
    /// A corrector that opens its own backend (through [`Backend::open`]) as `options.backend` asks.
    pub fn new(camera: Camera, r_ic: Matrix3<f64>, options: CorrectorOptions) -> Result<Self> {
        let opened = Backend::open(options.backend)?;
        let mut c = Self::on(camera, r_ic, options, &opened.backend)?;
        c.fallback = opened.fallback;
        Ok(c)
    }

    /// A corrector on an open backend; `options.backend` only says what becomes of a frame the GPU
    /// cannot hold: with `Auto` the CPU twin levels it ([`Corrector::cpu_frames`]), else it fails.
    pub fn on(
        camera: Camera,
        r_ic: Matrix3<f64>,
        options: CorrectorOptions,
        backend: &Backend,
    ) -> Result<Self> {
        options.validate()?;
        check_mounting(&camera, &r_ic)?;
        Ok(Corrector {
            camera,
            lens: LensModel::of(&camera),
            r_ic,
            options,
            warper: Warper::for_choice(backend, options.backend)?,
            engine_name: backend.describe(),
            fallback: None,
        })
    }

    /// A corrector on the caller's device and queue (for embedding in another GPU pipeline).
    #[cfg(feature = "gpu")]
    pub fn with_device(
        camera: Camera,
        r_ic: Matrix3<f64>,
        options: CorrectorOptions,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
    ) -> Result<Self> {
        options.validate()?;
        check_mounting(&camera, &r_ic)?;
        Ok(Corrector {
            camera,
            lens: LensModel::of(&camera),
            r_ic,
            options,
            warper: Warper::with_device(device, queue)?.falling_back_for(options.backend),
            engine_name: "gpu: caller's device".into(),
            fallback: None,
        })
    }

    /// How frames for this corrector are read from files: its budget and its camera's size.
    pub fn read_options(&self) -> crate::image::ReadOptions {
        crate::image::ReadOptions {
            max_pixels: self.options.max_pixels,
            expected_size: Some((self.camera.width, self.camera.height)),
        }
    }

    /// Why `Auto` fell back to the CPU, if it did.
    pub fn fallback_reason(&self) -> Option<&str> {
        self.fallback.as_deref()
    }

    /// How many frames the CPU twin levelled because the GPU could not hold them: with
    /// [`BackendChoice::Auto`] such a frame (a 16-bit frame wider than the device's largest texture,
    /// turned by the levelling) goes to the CPU instead of failing; with `Gpu` it fails.
    pub fn cpu_frames(&self) -> u64 {
        self.warper.cpu_frames()
    }

    /// Whether a frame fits the warp engine, as a copy a stage ahead of it checks maps with.
    pub fn device_fit(&self) -> crate::warp::DeviceFit {
        self.warper.device_fit()
    }

    /// What runs the warp ("cpu" or "gpu: " and the adapter).
    pub fn engine_name(&self) -> String {
        self.engine_name.clone()
    }

    /// The homography (undistorted input pixel -> output pixel) and output size for a reading.
    pub fn homography(&self, reading: &Reading) -> Result<(Matrix3<f64>, (u32, u32))> {
        self.planner().homography(reading)
    }

    /// The warp map for a reading (map generation, separate from applying it).
    pub fn map(&self, reading: &Reading) -> Result<WarpMap> {
        let (h, size) = self.homography(reading)?;
        WarpMap::with_lens(self.lens, (self.camera.width, self.camera.height), &h, size)
    }

    /// Levels `frame` into `out` (reusing its allocation); returns the homography used.
    pub fn correct_into<'a>(
        &mut self,
        frame: impl Into<ImageView<'a>>,
        reading: &Reading,
        out: &mut Image,
    ) -> Result<Matrix3<f64>> {
        let frame = frame.into();
        let (map, h) = self.planner().map_for(frame, reading)?;
        self.warper.warp_into(&map, frame, out)?;
        Ok(h)
    }

    /// Levels a borrowed `frame` into a caller's buffer `out` (a numpy array), which must already
    /// have the levelled frame's size (that of [`Corrector::homography`]) and the frame's pixel type;
    /// returns the homography used.
    pub fn correct_view<'a>(
        &mut self,
        frame: impl Into<ImageView<'a>>,
        reading: &Reading,
        out: ImageViewMut<'_>,
    ) -> Result<Matrix3<f64>> {
        let frame = frame.into();
        let (map, h) = self.planner().map_for(frame, reading)?;
        self.warper.warp_view(&map, frame, out)?;
        Ok(h)
    }

    /// Levels `frame` into a new image; returns it and the homography used.
    pub fn correct<'a>(
        &mut self,
        frame: impl Into<ImageView<'a>>,
        reading: &Reading,
    ) -> Result<(Image, Matrix3<f64>)> {
        let frame = frame.into();
        let mut out = Image::new(0, 0, frame.format);
        let h = self.correct_into(frame, reading, &mut out)?;
        Ok((out, h))
    }

    /// Levels a stream of frames pulled one at a time, overlapping the upload of frame n+1 with the
    /// work on frame n on the GPU. `frames` yields `(frame, reading)`; a frame may be owned (an
    /// endless camera stream: at most two are held) or borrowed. `sink` receives `(index, frame,
    /// levelled, homography)` in order as soon as each is done, the frame handed back for reuse. The
    /// first frame that cannot be levelled (its reading, its size) ends the stream with its error,
    /// after the frames before it were handed out.
    pub fn correct_stream<I, T, F>(&mut self, frames: I, mut sink: F) -> Result<()>
    where
        I: IntoIterator<Item = (T, Reading)>,
        T: std::borrow::Borrow<Image>,
        F: FnMut(usize, T, &Image, &Matrix3<f64>) -> Result<()>,
    {
        let failed: std::cell::RefCell<Option<Error>> = Default::default();
        // The homographies of the frames in flight (at most two), oldest first.
        let pending: std::cell::RefCell<std::collections::VecDeque<Matrix3<f64>>> =
            Default::default();
        let planner = self.planner();
        let jobs = frames.into_iter().map_while(|(frame, reading)| {
            match planner.map_for(frame.borrow(), &reading) {
                Ok((map, h)) => {
                    pending.borrow_mut().push_back(h);
                    Some((map, frame))
                }
                Err(e) => {
                    *failed.borrow_mut() = Some(e);
                    None
                }
            }
        });
        self.warper.warp_stream(jobs, |i, frame, levelled| {
            let h = pending
                .borrow_mut()
                .pop_front()
                .ok_or_else(|| Error::Gpu("a levelled frame came back without its map".into()))?;
            sink(i, frame, levelled, &h)
        })?;
        match failed.into_inner() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Levels `(map, frame)` pairs made by [`Corrector::planner`] (maps made ahead, e.g. on another
    /// thread), pulled one at a time; `sink` gets `(index, frame, levelled)` in order.
    pub fn warp_stream<I, T, F>(&mut self, jobs: I, sink: F) -> Result<()>
    where
        I: IntoIterator<Item = (WarpMap, T)>,
        T: std::borrow::Borrow<Image>,
        F: FnMut(usize, T, &Image) -> Result<()>,
    {
        self.warper.warp_stream(jobs, sink)
    }

    /// [`Corrector::warp_stream`] with each levelled frame written into a buffer from `buffer` (a
    /// caller's pool) and handed to `sink` by value (see [`Warper::warp_stream_into`]).
    pub fn warp_stream_into<I, T, B, F>(&mut self, jobs: I, buffer: B, sink: F) -> Result<()>
    where
        I: IntoIterator<Item = (WarpMap, T)>,
        T: std::borrow::Borrow<Image>,
        B: FnMut() -> Result<Image>,
        F: FnMut(usize, T, Image) -> Result<()>,
    {
        self.warper.warp_stream_into(jobs, buffer, sink)
    }

    /// What makes a frame's map from its reading, apart from the warp engine (a copy: it may go to
    /// another thread).
    pub fn planner(&self) -> Planner {
        Planner {
            camera: self.camera,
            lens: self.lens,
            r_ic: self.r_ic,
            options: self.options,
        }
    }
}

/// Makes the warp map of a frame from its reading: the levelling of [`Corrector::homography`] and the
/// camera's lens model ([`Corrector::planner`]).
#[derive(Debug, Clone, Copy)]
pub struct Planner {
    camera: Camera,
    lens: Option<LensModel>,
    r_ic: Matrix3<f64>,
    options: CorrectorOptions,
}

impl Planner {
    /// The homography (undistorted input pixel -> output pixel) and output size for a reading.
    pub fn homography(&self, reading: &Reading) -> Result<(Matrix3<f64>, (u32, u32))> {
        let lv = level(&self.camera, &self.r_ic, reading, self.options.alpha, None)?;
        let (h, size) = plan_canvas(&self.camera, &lv.h12, self.options.canvas)?;
        // The budget bounds what is written as well as what is read: a fitted canvas grows with
        // the tilt and the lens (up to `MAX_FIT_AREA_RATIO` times the frame).
        let pixels = u64::from(size.0) * u64::from(size.1);
        let own = u64::from(self.camera.width) * u64::from(self.camera.height);
        if pixels > self.options.max_pixels && pixels > own {
            return Err(Error::setting(
                "max_pixels",
                format!(
                    "the levelled canvas at theta={}°, phi={}° would be {}x{} ({:.2} megapixels), \
                     over the budget of {} megapixels of every frame read or written; raise the \
                     budget, or level onto the input's own size",
                    reading.theta_deg,
                    reading.phi_deg,
                    size.0,
                    size.1,
                    pixels as f64 / 1e6,
                    self.options.max_pixels as f64 / 1e6
                ),
            ));
        }
        Ok((h, size))
    }

    /// The map of `frame` (checked against the camera's size) for `reading`, and its homography.
    pub fn map_for<'a>(
        &self,
        frame: impl Into<ImageView<'a>>,
        reading: &Reading,
    ) -> Result<(WarpMap, Matrix3<f64>)> {
        let frame = frame.into();
        self.camera.check_size("frame", frame.width, frame.height)?;
        let (h, size) = self.homography(reading)?;
        let (map, h) = self.map_for_homography(frame, &h, size)?;
        if !map.shows_input() {
            let (with, suspect) = match self.options.alpha {
                Some(a) => (
                    format!(" with the heading rotation alpha={}°", a.to_degrees()),
                    "the reading this frame's, the calibration this camera's, and alpha the \
                     heading you meant",
                ),
                None => (
                    String::new(),
                    "the reading this frame's, and the calibration this camera's",
                ),
            };
            return Err(Error::Degenerate(format!(
                "the reading theta={}°, phi={}°{with} turns the whole view off the canvas: the \
                 levelled frame would hold no pixel of the input (is {suspect}?)",
                reading.theta_deg, reading.phi_deg
            )));
        }
        Ok((map, h))
    }

    /// The map of `frame` for a homography `h` (undistorted input pixel -> output pixel) made
    /// another way, with its output size.
    pub fn map_for_homography<'a>(
        &self,
        frame: impl Into<ImageView<'a>>,
        h: &Matrix3<f64>,
        size: (u32, u32),
    ) -> Result<(WarpMap, Matrix3<f64>)> {
        let frame = frame.into();
        self.camera.check_size("frame", frame.width, frame.height)?;
        let map = WarpMap::with_lens(self.lens, (self.camera.width, self.camera.height), h, size)?;
        Ok((map, *h))
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The corrector's settings.
    pub fn options(&self) -> &CorrectorOptions {
        &self.options
    }

    /// The calibration's `R_ic`.
    pub fn r_ic(&self) -> &Matrix3<f64> {
        &self.r_ic
    }
}

/// Image file extensions a batch picks up (JPEG's `.jfif`, `.jpe` and `.jif` too: Windows saves
/// `.jfif`, and a `--fps` batch that left one out gave every later frame the time of the one before).
pub const IMAGE_EXTENSIONS: [&str; 12] = [
    "png", "jpg", "jpeg", "jfif", "jpe", "jif", "tif", "tiff", "pnm", "pgm", "ppm", "pam",
];

/// Extensions of image formats plumbline does not read (in lower case). A batch's folder entry of
/// one takes its place and is named as failed, as a folder or a dangling link of an image name is:
/// left out, a `.webp` among the `.jpg`s of a `--fps` batch gave every later frame the time and
/// reading of the one before it, and a name-matched batch dropped a frame that had a reading
/// without a word.
pub const FOREIGN_IMAGE_EXTENSIONS: [&str; 24] = [
    "bmp", "dib", "gif", "webp", "heic", "heif", "avif", "jxl", "jp2", "j2k", "jpx", "tga", "exr",
    "hdr", "psd", "ico", "pbm", "dng", "cr2", "cr3", "nef", "arw", "orf", "rw2",
];

/// Why an entry of a foreign image format ([`FOREIGN_IMAGE_EXTENSIONS`]) is not a frame.
fn foreign_format(path: &std::path::Path) -> Option<String> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    FOREIGN_IMAGE_EXTENSIONS.contains(&ext.as_str()).then(|| {
        format!(
            "is a .{ext} file, a format plumbline does not read (it reads PNG, JPEG, TIFF and \
             PNM): convert it first, e.g. `magick {} frame.png`",
            crate::io::file_name_of(path)
        )
    })
}

/// Whether `path` has an image's name: one of [`IMAGE_EXTENSIONS`], in any case.
pub fn is_image_name(path: &std::path::Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// What a batch did.
#[derive(Debug, Default)]
pub struct BatchReport {
    /// Frames written (file names).
    pub written: Vec<String>,
    /// Frames that failed, with a one-line reason naming them.
    pub failed: Vec<String>,
    /// Frames left as they were because their outputs were already done (they look whole and their
    /// sidecars read) (`skip_existing`): file names, in the batch's order.
    pub skipped: Vec<String>,
    /// The readings file's image names that no frame of the folder has (a frame missing or
    /// renamed, or a hidden name, which is no frame), in the file's order.
    pub unmatched: Vec<String>,
}

/// Where a batch's frames get their readings.
#[derive(Debug, Clone, Copy)]
pub enum BatchReadings<'a> {
    /// By file name.
    ByImage(&'a [crate::io::ReadingRow]),
    /// By time: the frame of index i (in file-name order) is at `i / fps` seconds.
    ByIndex {
        /// The timed readings.
        timed: &'a crate::io::TimedReadings,
        /// Frames per second.
        fps: f64,
    },
}

/// How a batch runs beyond its corrector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BatchOptions {
    /// Leaves frames whose output and sidecar both exist (outputs are written whole or not at all,
    /// so an interrupted batch resumes where it stopped).
    pub skip_existing: bool,
    /// The pipeline's queue depth.
    pub pipeline: crate::pipeline::PipelineOptions,
    /// Measures each levelled frame's mount drift ([`crate::watch::DriftWatch`], CPU, on the encode
    /// thread) into [`FrameRecord::drift_deg`].
    pub check_drift: bool,
    /// Levels a frame without a reading from its own vertical vanishing point
    /// ([`crate::watch::level_from_frame`], on the decode thread), marked `"vp"`; a frame with too
    /// few lines is still refused.
    pub fallback_vp: bool,
    /// Writes each output's pixels only. By default an output carries its input's ICC profile and
    /// EXIF block where its format holds them, the EXIF made true of the levelled frame (its size,
    /// no thumbnail, orientation 1: [`crate::image::metadata`]).
    pub strip_metadata: bool,
}

/// The drift check of a stream: one watch, rebuilt only when the output camera changes.
struct DriftCheck {
    watch: Option<crate::watch::DriftWatch>,
    camera: Camera,
    r_ic: Matrix3<f64>,
    options: CorrectorOptions,
}

impl DriftCheck {
    fn new(planner: &Planner) -> Self {
        DriftCheck {
            watch: None,
            camera: *planner.camera(),
            r_ic: *planner.r_ic(),
            options: *planner.options(),
        }
    }

    /// The drift of a frame levelled with `reading` through `map`.
    fn measure(
        &mut self,
        reading: &Reading,
        levelled: &Image,
        map: &WarpMap,
    ) -> Result<crate::watch::DriftMeasurement> {
        let lv = level(&self.camera, &self.r_ic, reading, self.options.alpha, None)?;
        let (out, _, _) = crate::watch::levelled_camera(&self.camera, &lv, self.options.canvas)?;
        let watch = match &mut self.watch {
            Some(w) => {
                w.set_output(out)?;
                w
            }
            None => self.watch.insert(crate::watch::DriftWatch::new(
                out,
                crate::detect::DetectOptions::default(),
                &Backend::Cpu,
            )?),
        };
        watch.measure_levelled(levelled, map)
    }
}

/// The image-only levelling of frames without a reading: one detector on the raw camera.
struct VpFallback {
    detector: crate::detect::Detector,
    r_ic: Matrix3<f64>,
    alpha: Option<f64>,
}

impl VpFallback {
    fn new(planner: &Planner) -> Result<Self> {
        Ok(VpFallback {
            detector: crate::detect::Detector::on(
                *planner.camera(),
                crate::detect::DetectOptions::default(),
                &Backend::Cpu,
            )?,
            r_ic: *planner.r_ic(),
            alpha: planner.options().alpha,
        })
    }

    /// The reading the frame's own vertical implies (levelling through it gives the vanishing
    /// point's levelling).
    fn reading(&mut self, frame: &Image, name: &str) -> Result<Reading> {
        let fl = crate::watch::level_from_frame(&mut self.detector, frame, self.alpha, None)
            .map_err(|e| {
                Error::invalid(format!("frame {name}"), format!("has no reading, and {e}"))
            })?;
        crate::geometry::levelling::reading_from_up(&self.r_ic, &fl.up_cam)
    }
}

/// One frame of a batch or stream as it is written (the per-frame report's line).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// The frame's file name, or its 0-based index in a video.
    pub frame: String,
    /// Its time, seconds, where frames are timed.
    pub t: Option<f64>,
    /// The reading it was levelled with (`None` when levelled from its own vanishing point).
    pub reading: Option<Reading>,
    /// Where its levelling came from: `"reading"`, `"interpolated"` or `"vp"`.
    pub source: &'static str,
    /// Its homography (undistorted input pixel -> output pixel).
    pub h: Matrix3<f64>,
    /// Share of output pixels with a source ([`crate::pipeline::valid_fraction`]).
    pub valid_fraction: f64,
    /// Milliseconds from the start of its decoding to its output written.
    pub ms: f64,
    /// The mount-drift check's angle, degrees, where it ran and found enough lines.
    pub drift_deg: Option<f64>,
    /// The standard deviation of `drift_deg`, degrees
    /// ([`crate::watch::DriftMeasurement::sigma_deg`]).
    pub drift_sigma_deg: Option<f64>,
    /// The plumb lines the drift check found agreeing on the frame's vertical, where it ran (fewer
    /// than [`crate::watch::MIN_AGREEING_LINES`] give no `drift_deg`).
    pub drift_lines: Option<usize>,
}

/// The image files of a folder (regular files, or symlinks to them, with an image extension), sorted
/// by name.
pub fn image_files(dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
    Ok(image_entries(dir)?
        .into_iter()
        .filter(|p| is_image_name(p) && p.is_file())
        .collect())
}

/// Every entry of a folder with an image extension, ours or a foreign format's
/// ([`FOREIGN_IMAGE_EXTENSIONS`]), whatever it is (a FIFO, a folder, a dangling symlink...), in
/// natural name order ([`natural_order`]): a batch names the ones that have a reading but are not
/// frames. Hidden names (a leading `.`: macOS's `._view01.jpg` AppleDouble
/// files on FAT, exFAT and network shares, editors' and plumbline's own temporaries) are not
/// frames and are left out, so they never take a frame's place in a timed batch. What a batch of
/// `correct --input` goes through; an embedder's own batch does well to go through the same.
pub fn image_entries(dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| (is_image_name(p) || foreign_format(p).is_some()) && !is_hidden(p))
        .collect();
    files.sort_by(|a, b| natural_order(a.as_os_str(), b.as_os_str()));
    Ok(files)
}

/// Whether the file name starts with a `.`.
fn is_hidden(path: &std::path::Path) -> bool {
    path.file_name()
        .is_some_and(|n| n.as_encoded_bytes().first() == Some(&b'.'))
}

/// Names compared with their runs of digits as numbers: `frame2.jpg` before `frame10.jpg`, as
/// `ffmpeg -i clip.mp4 frame%d.jpg` numbers them (byte order would put frame10 second and give it
/// frame 2's time in a `--fps` batch). Equal numbers written differently (`01`, `1`) and everything
/// else fall back to byte order, so the order is total.
pub fn natural_order(a: &std::ffi::OsStr, b: &std::ffi::OsStr) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let (x, y) = (a.as_encoded_bytes(), b.as_encoded_bytes());
    let (mut i, mut j) = (0, 0);
    while i < x.len() && j < y.len() {
        if x[i].is_ascii_digit() && y[j].is_ascii_digit() {
            let run = |s: &[u8], k: usize| {
                let end = s[k..]
                    .iter()
                    .position(|c| !c.is_ascii_digit())
                    .map_or(s.len(), |n| k + n);
                (k, end)
            };
            let ((xs, xe), (ys, ye)) = (run(x, i), run(y, j));
            let trim = |s: &[u8]| {
                let zeros = s.iter().take_while(|&&c| c == b'0').count();
                s[zeros..].to_vec()
            };
            let (nx, ny) = (trim(&x[xs..xe]), trim(&y[ys..ye]));
            let by_value = nx.len().cmp(&ny.len()).then_with(|| nx.cmp(&ny));
            if by_value != Ordering::Equal {
                return by_value;
            }
            i = xe;
            j = ye;
        } else {
            if x[i] != y[j] {
                return x[i].cmp(&y[j]);
            }
            i += 1;
            j += 1;
        }
    }
    (x.len() - i).cmp(&(y.len() - j)).then_with(|| x.cmp(y))
}

/// Refuses a timed batch (`--fps`) whose frames' order by name is a guess: two names that differ
/// only in the zeros padding a number (`f1.jpg`, `f01.jpg`) or in case (`Frame2.jpg`,
/// `frame2.jpg`). Each frame takes its time from its place, so the
/// order decides which reading levels which frame; [`natural_order`] would settle such a tie by
/// bytes, which is no clock.
fn check_timed_order(files: &[std::path::PathBuf]) -> Result<()> {
    let key = |path: &std::path::Path| -> Vec<u8> {
        let name = crate::io::file_name_of(path).to_lowercase().into_bytes();
        let mut out = Vec::with_capacity(name.len());
        let mut k = 0;
        while k < name.len() {
            if name[k] == b'0' && (k == 0 || !name[k - 1].is_ascii_digit()) {
                // A run's leading zeros (but its last digit) are padding.
                let zeros = name[k..].iter().take_while(|&&c| c == b'0').count();
                let digit_after = name.get(k + zeros).is_some_and(u8::is_ascii_digit);
                k += if digit_after { zeros } else { zeros - 1 };
            }
            out.push(name[k]);
            k += 1;
        }
        out
    };
    let mut keyed: Vec<(Vec<u8>, &std::path::PathBuf)> =
        files.iter().map(|f| (key(f), f)).collect();
    keyed.sort();
    match keyed.windows(2).find(|w| w[0].0 == w[1].0) {
        Some(pair) => Err(Error::invalid(
            format!(
                "frames {} and {}",
                crate::io::file_name_of(pair[0].1),
                crate::io::file_name_of(pair[1].1)
            ),
            "differ only in a number's zero padding or in case, so their order by name, which \
             gives each frame its time under --fps, is a guess: rename one",
        )),
        None => Ok(()),
    }
}

/// Why `path` is not a frame: a FIFO, a folder, a dangling symlink or loop, another special file,
/// or a file of a format plumbline does not read.
pub(crate) fn not_a_frame(path: &std::path::Path) -> Option<String> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => foreign_format(path),
        Ok(m) => Some(format!(
            "is not a regular file ({})",
            crate::io::file_kind(&m)
        )),
        Err(e) => Some(format!("cannot be opened: {e}")),
    }
}

/// Levels every image of `in_dir` that has a reading, writing `out_dir/<name>` and the sidecar
/// `out_dir/<stem>.homography.json` together (both or neither). Decoding, the warp and encoding
/// overlap ([`crate::pipeline`]); memory is bounded by the queue depth whatever the number of frames.
/// A frame without a reading, one with a reading that is not a regular file, or one that fails, is
/// reported and skipped; the others are still written. `on_frame` gets each written frame's record,
/// and `progress(done, total)` is called after each frame, both in order. The output folder may not
/// be, hold or lie inside the input folder ([`crate::io::check_outputs`]). Each output carries its
/// input's ICC profile and EXIF block unless [`BatchOptions::strip_metadata`].
#[allow(
    clippy::result_large_err,
    reason = "a frame that cannot be read travels as its tag and error, once per frame"
)]
pub fn correct_batch(
    corrector: &mut Corrector,
    readings: &BatchReadings<'_>,
    in_dir: &std::path::Path,
    out_dir: &std::path::Path,
    options: &BatchOptions,
    mut progress: impl FnMut(usize, usize) + Send,
    mut on_frame: impl FnMut(&FrameRecord) -> Result<()> + Send,
) -> Result<BatchReport> {
    use crate::image::encode_file_with;
    use crate::pipeline::Levelling;
    crate::io::check_outputs(&[in_dir], &[out_dir])?;
    let files = image_entries(in_dir)?;
    if files.is_empty() {
        return Err(Error::invalid(
            in_dir.display().to_string(),
            format!("holds no images ({})", IMAGE_EXTENSIONS.join(", ")),
        ));
    }
    check_sidecars_distinct(&files, readings, out_dir, options.fallback_vp)?;
    if matches!(readings, BatchReadings::ByIndex { .. }) {
        check_timed_order(&files)?;
    }
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let outputs = |name: &str, path: &std::path::Path| batch_outputs(out_dir, name, path);
    let (frames, skipped) = batch_frames(&files, readings, out_dir, options.skip_existing);
    let total = frames.len();
    let read_options = corrector.read_options();
    let planner = corrector.planner();
    let (mut vp, mut drift) = stream_checks(&planner, options)?;
    let strip_metadata = options.strip_metadata;
    let source = frames
        .into_iter()
        .map(move |frame| decode_batch_frame(frame, &read_options, vp.as_mut(), strip_metadata));
    let mut report = BatchReport {
        skipped,
        unmatched: unmatched_readings(&files, readings),
        ..BatchReport::default()
    };
    // Each frame's files are written (staged) on the encode thread and synced and put in place, in
    // order, by a commit thread, so that one frame's sync overlaps the next one's writing.
    let (commit_tx, commit_rx) = std::sync::mpsc::sync_channel::<Written>(1);
    let report_ref = &mut report;
    std::thread::scope(|scope| {
        let committer = scope.spawn(move || -> Result<()> {
            for (done, (name, written)) in commit_rx.into_iter().enumerate() {
                // The frame's report line is written as its files are put in place, before a
                // signal can stop the run (a resumed batch would skip the frame, line or not).
                match written.and_then(|(staged, record, started)| {
                    staged.commit_with(|| {
                        on_frame(&FrameRecord {
                            ms: started.elapsed().as_secs_f64() * 1e3,
                            ..record
                        })
                    })
                }) {
                    Ok(line) => {
                        report_ref.written.push(name);
                        line?;
                    }
                    // Named by its frame where the error does not say which (a reading
                    // that turns the view off the canvas).
                    Err(e) => report_ref.failed.push(match e.to_string() {
                        m if m.contains(name.as_str()) => m,
                        m => format!("frame {name}: {m}"),
                    }),
                }
                progress(done + 1, total);
            }
            Ok(())
        });
        let ran = crate::pipeline::run(
            corrector,
            options.pipeline,
            source,
            move |(path, name, t, source, metadata): BatchTag, result| {
                let written = result.and_then(|l| {
                    let (target, sidecar_path) = outputs(&name, &path);
                    let image = encode_file_with(l.image, &target, &metadata)?;
                    let sidecar = crate::io::homography_json(&l.h);
                    let staged = crate::io::stage_atomic(&[
                        (&target, &image),
                        (&sidecar_path, &crate::io::Runs(&[&sidecar])),
                    ])?;
                    let reading = match l.levelling {
                        Levelling::Reading(r) => Some(r),
                        Levelling::Homography(..) => None,
                    };
                    let (drift_deg, drift_sigma_deg, drift_lines) =
                        drift_of(&mut drift, &reading, source, l.image, &l.map)?;
                    let record = FrameRecord {
                        frame: name.clone(),
                        t,
                        reading,
                        source: if reading.is_some() { source } else { "vp" },
                        h: l.h,
                        valid_fraction: crate::pipeline::valid_fraction(&l.map),
                        ms: f64::NAN,
                        drift_deg,
                        drift_sigma_deg,
                        drift_lines,
                    };
                    Ok((staged, record, l.started))
                });
                commit_tx
                    .send((name, written))
                    .map_err(|_| Error::invalid("batch", "the commit stage stopped"))
            },
        );
        let committed = committer
            .join()
            .map_err(|_| Error::invalid("batch", "the commit stage panicked"))?;
        // The commit stage's error (a report that cannot be written) first: the pipeline stops
        // because of it.
        committed.and(ran)
    })?;
    Ok(report)
}

/// The image names of readings by name that none of `files` has (none for timed readings): a
/// frame missing or renamed, or a name the folder's listing leaves out. One that differs from a
/// file's name only in case is left to that file's own error.
pub fn unmatched_readings(
    files: &[std::path::PathBuf],
    readings: &BatchReadings<'_>,
) -> Vec<String> {
    let BatchReadings::ByImage(rows) = readings else {
        return Vec::new();
    };
    // A name that differs from a frame's only in case is named in that frame's error.
    let names: std::collections::HashSet<String> = files
        .iter()
        .map(|f| crate::io::file_name_of(f).to_lowercase())
        .collect();
    rows.iter()
        .filter(|r| !names.contains(&r.image.to_lowercase()))
        .map(|r| r.image.clone())
        .collect()
}

/// A batch frame's tag through the pipeline: its path, name, time, where its reading came from,
/// and the metadata its output carries.
type BatchTag = (
    std::path::PathBuf,
    String,
    Option<f64>,
    &'static str,
    crate::image::Metadata,
);

/// Reads a batch frame, its metadata (unless `strip_metadata`) and its reading (or, with `vp`, the
/// frame's own vertical where it has none); why not, naming the frame.
#[allow(
    clippy::result_large_err,
    reason = "a frame that cannot be read travels as its tag and error, once per frame"
)]
fn decode_batch_frame(
    (path, name, reading, why_not, frame_t): BatchFrame,
    read_options: &crate::image::ReadOptions,
    vp: Option<&mut VpFallback>,
    strip_metadata: bool,
) -> std::result::Result<crate::pipeline::Decoded<BatchTag>, crate::pipeline::Unavailable<BatchTag>>
{
    use crate::image::{read_image_with, read_metadata, Metadata};
    use crate::pipeline::{Decoded, Levelling, Unavailable};
    let tag = (
        path.clone(),
        name.clone(),
        None,
        "reading",
        Metadata::default(),
    );
    let no_reading = || {
        Error::invalid(
            format!("frame {name}"),
            "has no reading in the readings file",
        )
    };
    let reading = match reading {
        Some(r) => r,
        None if vp.is_some() && why_not.is_none() => Err(no_reading()),
        None => {
            return Err(Unavailable {
                tag,
                error: no_reading(),
            })
        }
    };
    if let Some(why) = &why_not {
        let error = Error::invalid(format!("frame {name}"), why.clone());
        return Err(Unavailable { tag, error });
    }
    let frame = match read_image_with(&path, read_options) {
        Ok(f) => f,
        Err(error) => return Err(Unavailable { tag, error }),
    };
    // A levelled frame is upright as stored (module `image::metadata`).
    let metadata = match strip_metadata {
        true => Ok(Metadata::default()),
        false => read_metadata(&path).map(|m| Metadata { upright: true, ..m }),
    };
    let metadata = match metadata {
        Ok(m) => m,
        Err(error) => return Err(Unavailable { tag, error }),
    };
    let (reading, source, t) = match (reading, vp) {
        (Ok(x), _) => x,
        // No reading (none by name, or outside the timed readings' span): the frame's own vertical.
        (Err(_), Some(vp)) => match vp.reading(&frame, &name) {
            Ok(r) => (r, "vp", frame_t),
            Err(error) => return Err(Unavailable { tag, error }),
        },
        (Err(error), None) => return Err(Unavailable { tag, error }),
    };
    Ok(Decoded {
        tag: (path, name, t, source, metadata),
        frame,
        levelling: Levelling::Reading(reading),
    })
}

/// A batch frame on its way to the commit stage: its name and its staged files with its record, or
/// why it failed.
/// The record's `ms` is set when the files are in place, from the moment the frame's decoding began.
type Written = (
    String,
    Result<(crate::io::Staged, FrameRecord, std::time::Instant)>,
);

/// A frame of a batch: its path, name, reading (with its source and time; an error where it has
/// none), why it is not a frame, if it is not, and its time in a timed batch (which a frame
/// levelled from its own vertical, outside the readings' span, keeps).
type BatchFrame = (
    std::path::PathBuf,
    String,
    Option<Result<(Reading, &'static str, Option<f64>)>>,
    Option<String>,
    Option<f64>,
);

/// Refuses, before a batch starts, a file the run writes besides its frames (`what`, e.g. the
/// per-frame report) that is one of the input folder's images (a hard link to one too) or one of
/// the files the batch writes (`out_dir/<name>`, `out_dir/<stem>.homography.json`): the report would
/// replace the frame, or the frame the report. `in_dir` that is not a folder (a video) is left to
/// [`crate::io::check_outputs`]. A `path` that cannot be written as a file is refused too: a
/// folder, or one in a folder that does not exist and is not the output folder the batch makes
/// (found only when written, it failed after the first frame was in place).
pub fn check_batch_side_output(
    in_dir: &std::path::Path,
    out_dir: &std::path::Path,
    path: &std::path::Path,
) -> Result<()> {
    let parent = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    let out_dir = crate::io::resolve(out_dir);
    let in_output_folder = in_dir.is_dir() && crate::io::resolve(parent) == out_dir;
    if !in_output_folder || path.is_dir() {
        crate::io::check_output_kinds(&[path], &[])?;
    }
    if !in_dir.is_dir() {
        return Ok(());
    }
    let files = image_entries(in_dir)?;
    let inputs: Vec<&std::path::Path> = files.iter().map(|p| p.as_path()).collect();
    crate::io::check_outputs(&inputs, &[path])?;
    // Either folder may not exist yet (the batch creates the output folder): compared as they
    // will be, symlinks resolved in what exists.
    let Some(name) = path.file_name() else {
        return Ok(());
    };
    if !in_output_folder {
        return Ok(());
    }
    for f in &files {
        let (frame, sidecar) = batch_outputs(&out_dir, &crate::io::file_name_of(f), f);
        if let Some(hit) = [frame, sidecar]
            .into_iter()
            .find(|o| o.file_name() == Some(name))
        {
            return Err(Error::invalid(
                path.display().to_string(),
                format!(
                    "is where the batch writes {} (for the frame {}); give it another name",
                    crate::io::file_name_of(&hit),
                    f.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Refuses two frames of a batch that would write one sidecar (`view01.jpg` and `view01.png` both
/// write `view01.homography.json`), before any work: the last would replace the other's. Frames
/// already done count too (`skip_existing` would otherwise let the second replace the first's).
fn check_sidecars_distinct(
    files: &[std::path::PathBuf],
    readings: &BatchReadings<'_>,
    out_dir: &std::path::Path,
    fallback_vp: bool,
) -> Result<()> {
    let named: std::collections::HashSet<&str> = match readings {
        BatchReadings::ByImage(rows) => rows.iter().map(|r| r.image.as_str()).collect(),
        BatchReadings::ByIndex { .. } => Default::default(),
    };
    let mut seen: std::collections::HashMap<std::path::PathBuf, String> =
        std::collections::HashMap::new();
    for path in files {
        let name = crate::io::file_name_of(path);
        // Without a reading, a frame is levelled only from its own vertical (`fallback_vp`).
        if matches!(readings, BatchReadings::ByImage(_))
            && !named.contains(name.as_str())
            && !fallback_vp
        {
            continue; // not levelled (reported as without a reading): writes nothing
        }
        if foreign_format(path).is_some() {
            continue; // named as failed: writes nothing
        }
        let (_, sidecar) = batch_outputs(out_dir, &name, path);
        if let Some(other) = seen.insert(sidecar.clone(), name.clone()) {
            return Err(Error::invalid(
                format!("frames {other} and {name}"),
                format!(
                    "would both write the homography sidecar {}: rename one, or level them \
                     in separate batches",
                    sidecar.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Whether `target`, the output of the frame `input`, was written before: it looks whole
/// ([`looks_whole`]) and is a file of its own, not the input's bytes. A link in its place (to the
/// input, say), the input itself or a copy of it under the output's name is not an output: plumbline writes none (a link planted
/// there is replaced), and counted done it left the unlevelled input as the levelled frame.
fn done_before(input: &std::path::Path, target: &std::path::Path) -> bool {
    let link = std::fs::symlink_metadata(target).map_or(true, |m| m.file_type().is_symlink());
    let input_id = crate::io::file_id(input);
    !link
        && (input_id.is_none() || input_id != crate::io::file_id(target))
        && looks_whole(target)
        && !same_bytes(input, target)
}

/// Whether two files hold the same bytes (a copy of the input under the output's name, after a
/// `cp -r` or `rsync` of a folder: no levelled frame is its input). Read only where their sizes
/// agree.
fn same_bytes(a: &std::path::Path, b: &std::path::Path) -> bool {
    let len = |p: &std::path::Path| std::fs::metadata(p).map(|m| m.len()).ok();
    match (len(a), len(b)) {
        (Some(x), Some(y)) if x == y => {
            matches!((std::fs::read(a), std::fs::read(b)), (Ok(x), Ok(y)) if x == y)
        }
        _ => false,
    }
}

/// Whether an earlier output looks whole enough for `--skip-existing` to leave it: a regular file,
/// not empty, and for a JPEG or PNG ending as one ends (an EOI marker; the IEND chunk). plumbline
/// writes outputs whole or not at all, so this catches another writer's damage (a copy cut short, a
/// file emptied) without decoding every frame of a resumed batch; one that fails is levelled again.
fn looks_whole(path: &std::path::Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    const PNG_END: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82];
    let Ok(mut file) = std::fs::File::open(path) else {
        return false;
    };
    let len = match file.metadata() {
        Ok(m) if m.is_file() => m.len(),
        _ => return false,
    };
    let tail_len = match crate::image::format_for_path(path) {
        Ok(image::ImageFormat::Jpeg) => 2,
        Ok(image::ImageFormat::Png) => PNG_END.len(),
        _ => return len > 0,
    };
    let mut tail = vec![0u8; tail_len];
    if len < tail_len as u64
        || file.seek(SeekFrom::End(-(tail_len as i64))).is_err()
        || file.read_exact(&mut tail).is_err()
    {
        return false;
    }
    match tail_len {
        2 => tail == [0xFF, 0xD9],
        _ => tail == PNG_END,
    }
}

/// A batch frame's output and sidecar paths.
fn batch_outputs(
    out_dir: &std::path::Path,
    name: &str,
    path: &std::path::Path,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let stem = crate::io::file_stem_of(path);
    (
        out_dir.join(name),
        out_dir.join(format!("{stem}.homography.json")),
    )
}

/// The frames of a batch, in order, each with its reading; those already done (`skip_existing`)
/// are named and left.
fn batch_frames(
    files: &[std::path::PathBuf],
    readings: &BatchReadings<'_>,
    out_dir: &std::path::Path,
    skip_existing: bool,
) -> (Vec<BatchFrame>, Vec<String>) {
    let by_name: std::collections::HashMap<&str, &Reading> = match readings {
        BatchReadings::ByImage(rows) => rows
            .iter()
            .map(|r| (r.image.as_str(), &r.reading))
            .collect(),
        BatchReadings::ByIndex { .. } => Default::default(),
    };
    // Names are matched exactly; one that differs only in case is named in the frame's error.
    let by_lower: std::collections::HashMap<String, &str> =
        by_name.keys().map(|n| (n.to_lowercase(), *n)).collect();
    // The frames of the batch, in order; those already done are counted and left.
    let mut skipped = Vec::new();
    let mut frames = Vec::new();
    let mut index = 0u64;
    for path in files {
        let name = crate::io::file_name_of(path);
        let why_not = not_a_frame(path);
        let mut frame_t = None;
        // (reading, its source, the frame's time); a timed reading is matched by the frame's index.
        let reading: Option<Result<(Reading, &'static str, Option<f64>)>> = match readings {
            BatchReadings::ByImage(_) => match by_name.get(name.as_str()) {
                Some(r) => Some(Ok((**r, "reading", None))),
                None => by_lower.get(&name.to_lowercase()).map(|other| {
                    Err(Error::invalid(
                        format!("frame {name}"),
                        format!(
                            "has no reading in the readings file (it names {other}, which differs \
                             in case: names are matched exactly)"
                        ),
                    ))
                }),
            },
            // Every entry of an image name takes its place in a timed batch, a frame or not (a
            // dangling link, a folder): one dropped would give every later frame the reading of
            // the frame before it. One that is not a frame is named as failed.
            BatchReadings::ByIndex { timed, fps } => {
                let i = index;
                index += 1;
                let t = crate::io::frame_time(i, *fps);
                frame_t = t.as_ref().ok().copied();
                Some(t.and_then(|t| {
                    timed
                        .at(t)
                        .map(|(r, src)| (r, src.as_str(), Some(t)))
                        .map_err(|e| Error::invalid(format!("frame {name}"), e.to_string()))
                }))
            }
        };
        if reading.is_none() && why_not.is_some() {
            // Not a frame and not meant as one (no reading): not part of the batch.
            continue;
        }
        let (target, sidecar) = batch_outputs(out_dir, &name, path);
        if skip_existing
            && done_before(path, &target)
            && crate::io::read_homography(&sidecar).is_ok()
        {
            skipped.push(name);
            continue;
        }
        frames.push((path.clone(), name, reading, why_not, frame_t));
    }
    (frames, skipped)
}

/// The image-only levelling and the drift check a stream's options ask for.
fn stream_checks(
    planner: &Planner,
    options: &BatchOptions,
) -> Result<(Option<VpFallback>, Option<DriftCheck>)> {
    let vp = if options.fallback_vp {
        Some(VpFallback::new(planner)?)
    } else {
        None
    };
    Ok((vp, options.check_drift.then(|| DriftCheck::new(planner))))
}

/// What the drift check found in a levelled frame: its angle, that angle's standard deviation and
/// the agreeing plumb lines, where the check runs and the frame was levelled by a reading.
type DriftFigures = (Option<f64>, Option<f64>, Option<usize>);

/// The drift of a levelled frame (see [`DriftFigures`]).
fn drift_of(
    drift: &mut Option<DriftCheck>,
    reading: &Option<Reading>,
    source: &str,
    image: &Image,
    map: &WarpMap,
) -> Result<DriftFigures> {
    match (drift, reading) {
        (Some(d), Some(r)) if source != "vp" => {
            let m = d.measure(r, image, map)?;
            Ok((m.drift_deg, m.sigma_deg, Some(m.plumb_lines)))
        }
        _ => Ok((None, None, None)),
    }
}

/// What [`correct_video`] levelled: its frame count and what `ffprobe` said of the input.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct VideoLevelled {
    /// Frames levelled and written.
    pub frames: usize,
    /// The input's stream (an interlaced one was deinterlaced: [`crate::video::VideoInfo::interlaced`]).
    pub info: crate::video::VideoInfo,
    /// What the output does not keep of the input, one sentence each, for the caller to pass on:
    /// its streams other than the video and the sound ([`crate::video::VideoInfo::dropped`]), and
    /// samples of more than 8 bits written into an 8-bit codec
    /// ([`crate::video::eight_bit_codec`]).
    pub notes: Vec<String>,
}

/// How a frame of a timed stream (a video, or stills matched by index) gets its reading: from the
/// frame's index and time, seconds, its reading and where it came from (`"reading"` or
/// `"interpolated"`); an error names the frame.
pub type ReadingAt<'a> = dyn Fn(usize, f64) -> Result<(Reading, &'static str)> + Sync + 'a;

/// Levels the video `input` into `output` through `ffmpeg` ([`crate::video`]), decoding, warping
/// and encoding overlapped ([`crate::pipeline`]): every frame levelled with `reading_at(index, t)`
/// (t = index / fps from the video's start), frame rate and size kept (the corrector's canvas must
/// be the same size), 16-bit where the source has more than 8 bits. `on_frame` gets each frame's
/// record in order. The first frame that cannot be levelled stops the run with its error, and the
/// output is then not written (it is whole or absent). An interlaced video is deinterlaced first,
/// and a video whose frames change size is refused ([`crate::video`]). The output keeps the
/// input's sound, sample aspect ratio and colour tags, but no display rotation: its frames are
/// upright as stored.
#[allow(
    clippy::result_large_err,
    reason = "a frame that cannot be read travels as its tag and error, once per frame"
)]
pub fn correct_video(
    corrector: &mut Corrector,
    input: &std::path::Path,
    output: &std::path::Path,
    reading_at: &ReadingAt<'_>,
    options: &BatchOptions,
    mut progress: impl FnMut(usize) + Send,
    mut on_frame: impl FnMut(&FrameRecord) -> Result<()> + Send,
) -> Result<VideoLevelled> {
    use crate::pipeline::{Decoded, Levelling, Unavailable};
    use crate::video::{VideoReader, VideoWriter};
    crate::io::check_outputs(&[input], &[output])?;
    if corrector.options.canvas != Canvas::Same {
        return Err(Error::setting(
            "canvas",
            "a video keeps its frame size: levelling it needs the same-size canvas (no --fit or --crop)",
        ));
    }
    let mut reader = VideoReader::open(input)?;
    let info = reader.info().clone();
    check_video_frames(corrector, input, &info)?;
    let (cw, ch) = (corrector.camera.width, corrector.camera.height);
    let planner = corrector.planner();
    let (mut vp, mut drift) = stream_checks(&planner, options)?;
    // A levelled frame is upright as stored, so the output carries no display rotation: players
    // turning it by the input's (a phone's portrait tag, a camera's upside-down setting) would
    // turn it away from upright.
    let upright = crate::video::VideoInfo {
        rotation: 0,
        ..info.clone()
    };
    let mut writer = VideoWriter::create_like(output, &upright, (cw, ch), info.format())?;
    if info.audio.is_some() {
        writer.keep_audio_of(input);
    }
    let fps = info.fps;
    let mut index = 0usize;
    let mut ended = false;
    let source = std::iter::from_fn(|| {
        if ended {
            return None;
        }
        let i = index;
        index += 1;
        let t = i as f64 / fps;
        let tag = (i, t);
        match reader.next_frame() {
            Ok(Some(frame)) => {
                let found = match (reading_at(i, t), vp.as_mut()) {
                    (Ok(x), _) => Ok(x),
                    // No reading at this time: the frame's own vertical.
                    (Err(_), Some(vp)) => {
                        let name = format!("{i} (t = {t:.3} s) of {}", input.display());
                        vp.reading(&frame, &name).map(|r| (r, "vp"))
                    }
                    (Err(e), None) => Err(e),
                };
                Some(match found {
                    Ok((r, source)) => Ok(Decoded {
                        tag: (i, t, source),
                        frame,
                        levelling: Levelling::Reading(r),
                    }),
                    Err(error) => Err(Unavailable {
                        tag: (tag.0, tag.1, "reading"),
                        error,
                    }),
                })
            }
            Ok(None) => None,
            Err(error) => {
                ended = true;
                Some(Err(Unavailable {
                    tag: (tag.0, tag.1, "reading"),
                    error,
                }))
            }
        }
    });
    let mut frames = 0usize;
    crate::pipeline::run(
        corrector,
        options.pipeline,
        source,
        |(i, t, source): (usize, f64, &'static str), result| {
            let l = result?;
            writer.write(l.image)?;
            let reading = match l.levelling {
                Levelling::Reading(r) => Some(r),
                Levelling::Homography(..) => None,
            };
            let (drift_deg, drift_sigma_deg, drift_lines) =
                drift_of(&mut drift, &reading, source, l.image, &l.map)?;
            on_frame(&FrameRecord {
                frame: i.to_string(),
                t: Some(t),
                reading,
                source: if reading.is_some() { source } else { "vp" },
                h: l.h,
                valid_fraction: crate::pipeline::valid_fraction(&l.map),
                ms: l.started.elapsed().as_secs_f64() * 1e3,
                drift_deg,
                drift_sigma_deg,
                drift_lines,
            })?;
            frames += 1;
            progress(frames);
            Ok(())
        },
    )?;
    if frames == 0 {
        return Err(Error::invalid(
            input.display().to_string(),
            "holds no frames",
        ));
    }
    writer.finish()?;
    let notes = video_notes(&info, input, output);
    Ok(VideoLevelled {
        frames,
        info,
        notes,
    })
}

/// Whether the frames of the video `info` describes fit `corrector`: within its frame budget and
/// of its camera's size (a phone's portrait tag named where the stored frames are the camera's
/// turned), checked before any frame is decoded.
fn check_video_frames(
    corrector: &Corrector,
    input: &std::path::Path,
    info: &crate::video::VideoInfo,
) -> Result<()> {
    // The frame budget holds for a video's frames as for stills.
    let pixels = u64::from(info.width) * u64::from(info.height);
    if pixels > corrector.options.max_pixels {
        return Err(Error::parse(
            input,
            format!(
                "its frames are {}x{} pixels ({} MP), over the {} MP budget",
                info.width,
                info.height,
                crate::image::megapixels(pixels),
                crate::image::megapixels(corrector.options.max_pixels)
            ),
        ));
    }
    // The stills' message (`Camera::check_size`), with a hint where the player's rotation explains
    // the mismatch.
    let (cw, ch) = (corrector.camera.width, corrector.camera.height);
    let what = format!("{}: its frames", input.display());
    corrector
        .camera
        .check_size(what, info.width, info.height)
        .map_err(|e| match e {
            Error::Invalid {
                context,
                mut message,
            } if info.rotation.rem_euclid(180) == 90 && (info.height, info.width) == (cw, ch) => {
                message += &format!(
                    " (players turn them {}° to {cw}x{ch}, but plumbline levels frames as stored, \
                     the sensor's layout: calibrate the camera on stored frames, e.g. extracted \
                     with `ffmpeg -noautorotate`)",
                    info.rotation
                );
                Error::Invalid { context, message }
            }
            e => e,
        })
}

/// [`VideoLevelled::notes`] of levelling the video `info` describes from `input` into `output`.
fn video_notes(
    info: &crate::video::VideoInfo,
    input: &std::path::Path,
    output: &std::path::Path,
) -> Vec<String> {
    let mut notes = Vec::new();
    if !info.dropped.is_empty() {
        notes.push(format!(
            "{}: not carried into {}: {} (the levelled video holds its frames and its sound)",
            input.display(),
            output.display(),
            info.dropped.join(", ")
        ));
    }
    if let Some(codec) = crate::video::eight_bit_codec(output).filter(|_| info.deep) {
        notes.push(format!(
            "{}: {codec}, 8 bits a sample: the {} input's samples are rounded to 8 bits (.mp4, \
             .mov, .mkv, .ts and .webm keep 10)",
            output.display(),
            info.pix_fmt
        ));
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::natural_order;
    use std::ffi::OsStr;

    #[test]
    fn names_sort_with_their_numbers_as_numbers() {
        let mut names = vec![
            "frame10.jpg",
            "frame2.jpg",
            "frame1.jpg",
            "frame02.jpg",
            "b.jpg",
            "a10b2.jpg",
            "a10b10.jpg",
            "a9.jpg",
            "frame.jpg",
        ];
        names.sort_by(|a, b| natural_order(OsStr::new(a), OsStr::new(b)));
        assert_eq!(
            names,
            [
                "a9.jpg",
                "a10b2.jpg",
                "a10b10.jpg",
                "b.jpg",
                "frame.jpg",
                "frame1.jpg",
                "frame02.jpg",
                "frame2.jpg",
                "frame10.jpg",
            ]
        );
    }
}
