//! The pipelined stream: decode, warp and encode of a stream of frames overlapped on threads, with a
//! bounded number of frames in flight, so the warp does not wait for the codecs nor the codecs for the
//! warp (on two cores, decoding and encoding a 12 MP JPEG cost more than its warp).
//!
//! Three stages joined by bounded channels of [`PipelineOptions::depth`] frames:
//! * **decode** (a worker thread): pulls the caller's frame source (files, a video pipe) one frame
//!   at a time;
//! * **warp** (the calling thread, which owns the [`Corrector`] and its GPU device): its map from the
//!   frame's levelling, then [`Corrector::warp_stream_into`] straight into a buffer of a pool (on the
//!   GPU the upload of frame n+1 overlaps the work on frame n);
//! * **encode** (a worker thread): hands each levelled frame to the caller's sink, in order, as soon
//!   as it is done; its buffer then returns to the pool.
//!
//! Memory is bounded by the depth whatever the number of frames: one decoded frame in the decoder,
//! at most `depth` waiting for the warp, one in the warp (two on the GPU), and as many levelled
//! buffers as the warp, the channel and the encoder hold. A frame that fails (it
//! does not decode, its reading cannot level it) reaches the sink as a failure in its place, and the
//! stream goes on; a sink error (a broken output pipe) stops every stage.

use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::Instant;

use nalgebra::Matrix3;

use crate::correct::{Corrector, Planner};
use crate::error::{Error, Result};
use crate::geometry::Reading;
use crate::image::{Image, PixelFormat};
use crate::warp::WarpMap;

/// Frames each channel between two stages holds by default: none, each frame handed straight from
/// one stage to the next. The three stages still overlap, and the frames alive at once (two inputs and
/// two levelled frames on the CPU, one more of each on the GPU) are all there from the third frame on,
/// so a batch's memory is the same over 6 frames as over 60; a depth of 1 measured no faster on 12 MP
/// batches and holds two frames more (README "Streams").
pub const DEFAULT_DEPTH: usize = 0;

/// How a pipelined stream runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PipelineOptions {
    /// Frames each channel between two stages holds besides those the stages work on (0: a frame
    /// is handed over when the next stage takes it).
    pub depth: usize,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            depth: DEFAULT_DEPTH,
        }
    }
}

/// How a frame is levelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Levelling {
    /// From its inclinometer reading (and the corrector's calibration).
    Reading(Reading),
    /// By a homography made another way (undistorted input pixel -> output pixel) and its output
    /// size, e.g. from the frame's own vertical vanishing point.
    Homography(Matrix3<f64>, (u32, u32)),
}

/// A decoded frame, what identifies it (`tag`: its name or index) and how to level it.
#[derive(Debug)]
pub struct Decoded<T> {
    /// The caller's name for the frame.
    pub tag: T,
    /// The raw frame.
    pub frame: Image,
    /// How to level it.
    pub levelling: Levelling,
}

/// A frame the source could not provide: its tag and why.
#[derive(Debug)]
pub struct Unavailable<T> {
    /// The caller's name for the frame.
    pub tag: T,
    /// Why (one line naming the frame).
    pub error: Error,
}

/// What the sink gets for a levelled frame.
#[derive(Debug)]
pub struct Levelled<'a> {
    /// The levelled frame.
    pub image: &'a Image,
    /// Its homography (undistorted input pixel -> output pixel).
    pub h: Matrix3<f64>,
    /// Its map (for the share of output pixels with a source, [`valid_fraction`]).
    pub map: WarpMap,
    /// How it was levelled.
    pub levelling: Levelling,
    /// When its decoding began.
    pub started: Instant,
}

/// What travels from the warp to the encoder.
#[allow(
    clippy::large_enum_variant,
    reason = "one per frame through a channel of a few; boxing the frame's record would only add an allocation"
)]
enum Done<T> {
    Levelled {
        tag: T,
        image: Image,
        h: Matrix3<f64>,
        map: WarpMap,
        levelling: Levelling,
        started: Instant,
    },
    Failed(Unavailable<T>),
}

/// A decoded frame on its way to the warp, with the moment its decoding began.
type Incoming<T> = std::result::Result<(Decoded<T>, Instant), Unavailable<T>>;

/// Runs a stream through the three stages. `source` yields frames (or the failure to provide one)
/// and runs on the decode thread; `sink` gets each frame's tag and its levelled result (or its
/// failure) in order, on the encode thread. Returns the sink's first error, or a device error of the
/// warp; per-frame failures go to the sink, not here.
pub fn run<T, S, K>(
    corrector: &mut Corrector,
    options: PipelineOptions,
    source: S,
    mut sink: K,
) -> Result<()>
where
    T: Send,
    S: Iterator<Item = std::result::Result<Decoded<T>, Unavailable<T>>> + Send,
    K: FnMut(T, std::result::Result<Levelled<'_>, Error>) -> Result<()> + Send,
{
    let depth = options.depth;
    let (in_tx, in_rx) = sync_channel::<Incoming<T>>(depth);
    let (done_tx, done_rx) = sync_channel::<Done<T>>(depth);
    let (pool_tx, pool_rx) = sync_channel::<Image>(depth + 3);
    let planner = corrector.planner();
    std::thread::scope(|scope| {
        // Decode.
        let decoder = scope.spawn(move || decode_stage(source, in_tx));
        // Encode.
        let encoder = scope.spawn(move || encode_stage(done_rx, pool_tx, &mut sink));
        // Warp, here.
        let warped = warp_stage(corrector, &planner, in_rx, done_tx, pool_rx, depth);
        let encoded = encoder
            .join()
            .map_err(|_| Error::Gpu("the encode stage panicked".into()))?;
        decoder
            .join()
            .map_err(|_| Error::Gpu("the decode stage panicked".into()))?;
        // The sink's error first (the warp stops when the sink does).
        encoded.and(warped)
    })
}

fn decode_stage<T, S>(source: S, tx: SyncSender<Incoming<T>>)
where
    S: Iterator<Item = std::result::Result<Decoded<T>, Unavailable<T>>>,
{
    let mut source = source;
    loop {
        let started = Instant::now();
        let Some(item) = source.next() else {
            return;
        };
        // A closed channel: the later stages stopped (a sink error); stop pulling.
        if tx.send(item.map(|d| (d, started))).is_err() {
            return;
        }
    }
}

fn warp_stage<T>(
    corrector: &mut Corrector,
    planner: &Planner,
    rx: Receiver<Incoming<T>>,
    tx: SyncSender<Done<T>>,
    pool: Receiver<Image>,
    depth: usize,
) -> Result<()> {
    // Frames whose map could not be made go straight to the encoder, in their place as nearly as
    // the two frames in flight allow.
    let fail_tx = tx.clone();
    // A frame the device cannot hold (with `--backend gpu`) fails alone, named, as a frame whose
    // map could not be made; the stream goes on.
    let fit = corrector.device_fit();
    let jobs = rx.into_iter().filter_map(|item| {
        let (d, started) = match item {
            Ok(x) => x,
            Err(u) => {
                let _ = fail_tx.send(Done::Failed(u));
                return None;
            }
        };
        let made = match d.levelling {
            Levelling::Reading(r) => planner.map_for(&d.frame, &r),
            Levelling::Homography(h, size) => planner.map_for_homography(&d.frame, &h, size),
        }
        .and_then(|(map, h)| fit.check(&map, d.frame.format).map(|()| (map, h)));
        match made {
            Ok((map, h)) => Some((map, Job { d, h, map, started })),
            Err(error) => {
                let _ = fail_tx.send(Done::Failed(Unavailable { tag: d.tag, error }));
                None
            }
        }
    });
    // Levelled frames are warped straight into buffers of a pool that the encoder gives back:
    // at most the warp's (two on the GPU), the channel's and the encoder's exist.
    let mut allocated = 0usize;
    let most = depth + 3;
    let buffer = || match pool.try_recv() {
        Ok(b) => Ok(b),
        Err(_) if allocated < most => {
            allocated += 1;
            Ok(Image::new(0, 0, PixelFormat::Gray8))
        }
        Err(_) => pool
            .recv()
            .map_err(|_| Error::Gpu("the encode stage stopped".into())),
    };
    let result = corrector.warp_stream_into(jobs, buffer, |_, job, image| {
        let Job { d, h, map, started } = job;
        tx.send(Done::Levelled {
            tag: d.tag,
            image,
            h,
            map,
            levelling: d.levelling,
            started,
        })
        .map_err(|_| Error::Gpu("the encode stage stopped".into()))
    });
    drop(tx);
    drop(fail_tx);
    result
}

/// A frame in the warp: the decoded frame, its homography and map.
struct Job<T> {
    d: Decoded<T>,
    h: Matrix3<f64>,
    map: WarpMap,
    started: Instant,
}

impl<T> std::borrow::Borrow<Image> for Job<T> {
    fn borrow(&self) -> &Image {
        &self.d.frame
    }
}

fn encode_stage<T, K>(rx: Receiver<Done<T>>, pool: SyncSender<Image>, sink: &mut K) -> Result<()>
where
    K: FnMut(T, std::result::Result<Levelled<'_>, Error>) -> Result<()>,
{
    for done in rx {
        match done {
            Done::Levelled {
                tag,
                image,
                h,
                map,
                levelling,
                started,
            } => {
                let result = sink(
                    tag,
                    Ok(Levelled {
                        image: &image,
                        h,
                        map,
                        levelling,
                        started,
                    }),
                );
                // The pool may be full or gone (the warp finished): the buffer is then dropped.
                let _ = pool.try_send(image);
                result?;
            }
            Done::Failed(u) => sink(u.tag, Err(u.error))?,
        }
    }
    Ok(())
}

/// Points of the grid on which [`valid_fraction`] samples a map, along each axis.
pub const VALID_FRACTION_GRID: u32 = 64;

/// Output pixel (column or row) `i` of the [`VALID_FRACTION_GRID`] points along a side of `side`
/// pixels: the pixel centre nearest the grid point `(i + 1/2) side / n - 1/2` (a point between
/// centres may have a source where no pixel has one).
pub fn grid_pixel(i: u32, side: u32) -> f64 {
    let n = f64::from(VALID_FRACTION_GRID);
    (((f64::from(i) + 0.5) * f64::from(side) / n - 0.5).round())
        .clamp(0.0, f64::from(side.max(1)) - 1.0)
}

/// The [`VALID_FRACTION_GRID`]-square grid of output pixels ([`grid_pixel`]) of an output of
/// `(w, h)` pixels, row by row.
pub fn grid_pixels((w, h): (u32, u32)) -> impl Iterator<Item = (f64, f64)> {
    let n = VALID_FRACTION_GRID;
    (0..n).flat_map(move |j| (0..n).map(move |i| (grid_pixel(i, w), grid_pixel(j, h))))
}

/// The share of a map's output pixels that have a source, estimated on [`grid_pixels`] (f64 map).
pub fn valid_fraction(map: &WarpMap) -> f64 {
    let valid = grid_pixels(map.out_size)
        .filter(|&(x, y)| map.source(x, y).is_some())
        .count();
    valid as f64 / f64::from(VALID_FRACTION_GRID * VALID_FRACTION_GRID)
}
