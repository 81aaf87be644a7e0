//! The corrector: built once per camera and calibration, it levels frame after frame (Figure 4 of the
//! paper: reading -> alpha, `H_12` -> fused undistortion + levelling warp), on the GPU when one is
//! available, reusing its buffers and pipelines, or on the CPU twin.

use nalgebra::Matrix3;

use crate::backend::{Backend, BackendChoice};
use crate::error::{Error, Result};
use crate::geometry::{level, Camera, Reading};
use crate::image::Image;
use crate::warp::canvas::{plan_canvas, Canvas};
use crate::warp::{LensModel, WarpMap, Warper};

/// How a [`Corrector`] works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectorOptions {
    /// GPU, CPU, or GPU when available (used by [`Corrector::new`], which opens its own backend).
    pub backend: BackendChoice,
    /// Output canvas.
    pub canvas: Canvas,
    /// Heading rotation `alpha` in radians; `None` keeps the camera's heading (the contract's rule).
    pub alpha: Option<f64>,
    /// Largest frame [`correct_batch`] reads from a file, pixels: a header claiming more is refused
    /// before decoding (and so is one whose size is not the camera's).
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
    /// Checks the settings, naming the bad one: `alpha`, when given, must be finite.
    pub fn validate(&self) -> Result<()> {
        if let Some(alpha) = self.alpha {
            if !alpha.is_finite() {
                return Err(Error::setting(
                    "alpha",
                    format!("the heading rotation alpha must be a finite angle, got {alpha}"),
                ));
            }
        }
        Ok(())
    }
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

    /// A corrector on an open backend (`options.backend` is not consulted).
    pub fn on(
        camera: Camera,
        r_ic: Matrix3<f64>,
        options: CorrectorOptions,
        backend: &Backend,
    ) -> Result<Self> {
        options.validate()?;
        Ok(Corrector {
            camera,
            lens: LensModel::of(&camera),
            r_ic,
            options,
            warper: Warper::on(backend)?,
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
        Ok(Corrector {
            camera,
            lens: LensModel::of(&camera),
            r_ic,
            options,
            warper: Warper::with_device(device, queue)?,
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

    /// What runs the warp ("cpu" or "gpu: " and the adapter).
    pub fn engine_name(&self) -> String {
        self.engine_name.clone()
    }

    /// The homography (undistorted input pixel -> output pixel) and output size for a reading.
    pub fn homography(&self, reading: &Reading) -> Result<(Matrix3<f64>, (u32, u32))> {
        let lv = level(&self.camera, &self.r_ic, reading, self.options.alpha, None)?;
        plan_canvas(&self.camera, &lv.h12, self.options.canvas)
    }

    /// The warp map for a reading (map generation, separate from applying it).
    pub fn map(&self, reading: &Reading) -> Result<WarpMap> {
        let (h, size) = self.homography(reading)?;
        WarpMap::with_lens(self.lens, (self.camera.width, self.camera.height), &h, size)
    }

    /// Levels `frame` into `out` (reusing its allocation); returns the homography used.
    pub fn correct_into(
        &mut self,
        frame: &Image,
        reading: &Reading,
        out: &mut Image,
    ) -> Result<Matrix3<f64>> {
        if (frame.width, frame.height) != (self.camera.width, self.camera.height) {
            return Err(Error::invalid(
                "frame",
                format!(
                    "is {}x{} but the camera file describes {}x{} images",
                    frame.width, frame.height, self.camera.width, self.camera.height
                ),
            ));
        }
        let (h, size) = self.homography(reading)?;
        let map = WarpMap::with_lens(self.lens, (frame.width, frame.height), &h, size)?;
        self.warper.warp_into(&map, frame, out)?;
        Ok(h)
    }

    /// Levels `frame` into a new image; returns it and the homography used.
    pub fn correct(&mut self, frame: &Image, reading: &Reading) -> Result<(Image, Matrix3<f64>)> {
        let mut out = Image::new(0, 0, frame.format);
        let h = self.correct_into(frame, reading, &mut out)?;
        Ok((out, h))
    }

    /// Levels a stream of frames, overlapping the upload of frame n+1 with the work on frame n on the
    /// GPU; `sink` receives `(index, levelled frame, homography)` in order.
    pub fn correct_stream<'a, I, F>(&mut self, frames: I, mut sink: F) -> Result<()>
    where
        I: IntoIterator<Item = (&'a Image, Reading)>,
        F: FnMut(usize, &Image, &Matrix3<f64>) -> Result<()>,
    {
        let mut maps = Vec::new();
        let mut jobs = Vec::new();
        for (frame, reading) in frames {
            let (h, size) = self.homography(&reading)?;
            maps.push(h);
            jobs.push((
                WarpMap::with_lens(self.lens, (self.camera.width, self.camera.height), &h, size)?,
                frame,
            ));
        }
        self.warper
            .warp_stream(jobs, |i, img| sink(i, img, &maps[i]))
    }
}

/// Image file extensions a batch picks up.
pub const IMAGE_EXTENSIONS: [&str; 9] = [
    "png", "jpg", "jpeg", "tif", "tiff", "pnm", "pgm", "ppm", "pam",
];

/// What a batch did.
#[derive(Debug, Default)]
pub struct BatchReport {
    /// Frames written (file names).
    pub written: Vec<String>,
    /// Frames that failed, with a one-line reason naming them.
    pub failed: Vec<String>,
}

/// The image files of a folder (regular files, or symlinks to them, with an image extension), sorted
/// by name.
pub fn image_files(dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
    Ok(image_entries(dir)?
        .into_iter()
        .filter(|p| p.is_file())
        .collect())
}

/// Every entry of a folder with an image extension, whatever it is (a FIFO, a folder, a dangling
/// symlink...), sorted by name: a batch names the ones that have a reading but are not frames.
fn image_entries(dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Why `path` is not a frame: a FIFO, a folder, a dangling symlink or loop, or another special file.
fn not_a_frame(path: &std::path::Path) -> Option<String> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => None,
        Ok(m) => Some(format!(
            "is not a regular file ({})",
            crate::io::file_kind(&m)
        )),
        Err(e) => Some(format!("cannot be opened: {e}")),
    }
}

/// Levels every image of `in_dir` that has a reading, writing `out_dir/<name>` and the sidecar
/// `out_dir/<stem>.homography.json` together (both or neither). A frame without a reading, one with a
/// reading that is not a regular file, or one that fails, is reported and skipped; the others are
/// still written. `progress(done, total)` is called after each frame. The output folder may not be,
/// hold or lie inside the input folder ([`crate::io::check_outputs`]).
pub fn correct_batch(
    corrector: &mut Corrector,
    readings: &[crate::io::ReadingRow],
    in_dir: &std::path::Path,
    out_dir: &std::path::Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<BatchReport> {
    use crate::image::{encode_image, read_image_with};
    crate::io::check_outputs(&[in_dir], &[out_dir])?;
    let files = image_entries(in_dir)?;
    if files.is_empty() {
        return Err(Error::invalid(
            in_dir.display().to_string(),
            format!("holds no images ({})", IMAGE_EXTENSIONS.join(", ")),
        ));
    }
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let by_name: std::collections::HashMap<&str, &Reading> = readings
        .iter()
        .map(|r| (r.image.as_str(), &r.reading))
        .collect();
    let mut report = BatchReport::default();
    let mut out = Image::new(0, 0, crate::image::PixelFormat::Gray8);
    for (i, path) in files.iter().enumerate() {
        let name = crate::io::file_name_of(path);
        let reading = by_name.get(name.as_str());
        let why_not = not_a_frame(path);
        if reading.is_none() && why_not.is_some() {
            // Not a frame and not meant as one (no reading): not part of the batch.
            continue;
        }
        let result = (|| -> Result<()> {
            let reading = reading.ok_or_else(|| {
                Error::invalid(
                    format!("frame {name}"),
                    "has no reading in the readings file",
                )
            })?;
            if let Some(why) = &why_not {
                return Err(Error::invalid(format!("frame {name}"), why.clone()));
            }
            let frame = read_image_with(path, &corrector.read_options())?;
            let h = corrector.correct_into(&frame, reading, &mut out)?;
            let target = out_dir.join(&name);
            let image = encode_image(&out, &target)?;
            let stem = crate::io::file_stem_of(path);
            let sidecar_path = out_dir.join(format!("{stem}.homography.json"));
            let sidecar = crate::io::homography_json(&h);
            crate::io::write_atomic_all(&[(&target, &image), (&sidecar_path, &sidecar)])
        })();
        match result {
            Ok(()) => report.written.push(name),
            Err(e) => report.failed.push(e.to_string()),
        }
        progress(i + 1, files.len());
    }
    Ok(report)
}
