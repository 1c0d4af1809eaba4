//! A bundle's model fed one video frame at a time: each frame is cropped around its tip
//! point, given its guidance channel and pushed into the model's stream; a prediction
//! rolls the policy out from the frames so far.
//!
//! A `causal` model streams (one CNN pass and O(T) attention per frame, core's
//! [`Stream`]); a `window` model cannot (every frame's guidance changes as points
//! arrive), so its crops are kept and the observation is encoded whole at each
//! prediction.

use core::mem::ManuallyDrop;
use core::ptr::NonNull;

use sutureformer_bundle::Bundle;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::model::{Model, Runtime, Stream};
use sutureformer_core::observe::{self, GuidanceMode, Track};
use sutureformer_core::rollout::rollout_with_goals;

use crate::Error;
use crate::error::During;

/// The most frames one prediction may cover (keeps a caller's typo from asking for
/// gigabytes).
pub const MAX_PREDICT: usize = 1 << 16;

/// The integer tip pixel of a clicked or labelled point: rounded half away from zero (as
/// core's densification rounds) and clamped into the frame.
pub fn tip_pixel(frame: FrameSize, x: f64, y: f64) -> Result<(i64, i64), Error> {
    if !(x.is_finite() && y.is_finite()) {
        return Err(Error::argument(
            "tip point",
            format!("({x}, {y}) is not finite"),
        ));
    }
    // `as` saturates; the clamp brings any value into the frame.
    Ok(frame.clamp_int(x.round() as i64, y.round() as i64))
}

/// Copies the `S×S` window centred on `(cx, cy)` (rows `cy - S/2 ..`, columns
/// `cx - S/2 ..`, as core's [`observe::crop_rgb`]) out of an RGBA frame (`W×H×4` bytes,
/// row-major, as `ImageData` holds it) into `out` as HWC RGB (`S×S×3`); pixels outside
/// the frame are 0 and alpha is dropped.
pub fn rgba_window(
    rgba: &[u8],
    frame: FrameSize,
    cx: i64,
    cy: i64,
    crop: usize,
    out: &mut [u8],
) -> Result<(), Error> {
    rgba_window_rows(rgba.len(), frame, cx, cy, crop, out, |at, row| {
        row.copy_from_slice(&rgba[at..at + row.len()]);
    })
}

/// [`rgba_window`] from a frame of `len` bytes that is not in this memory (a JS typed
/// array): `read(at, row)` must fill `row` with the frame's bytes `at .. at + row.len()`.
/// Only the window's rows are read (what the web page's `pushRgba` and `pushImageData`
/// copy into wasm: 64 KB for a 128-pixel window instead of a 4.5 MB frame).
pub fn rgba_window_rows(
    len: usize,
    frame: FrameSize,
    cx: i64,
    cy: i64,
    crop: usize,
    out: &mut [u8],
    mut read: impl FnMut(usize, &mut [u8]),
) -> Result<(), Error> {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let expected = w.checked_mul(h).and_then(|n| n.checked_mul(4));
    if expected != Some(len) {
        return Err(Error::argument(
            "RGBA frame",
            format!("{len} bytes for a {w}x{h} frame (W*H*4 expected)"),
        ));
    }
    if out.len() != crop * crop * 3 {
        return Err(Error::argument(
            "crop window",
            format!("{} bytes, S*S*3 = {} expected", out.len(), crop * crop * 3),
        ));
    }
    out.fill(0);
    let half = (crop / 2) as i64;
    let (x0, y0) = (cx.saturating_sub(half), cy.saturating_sub(half));
    let c_lo = x0.saturating_neg().clamp(0, crop as i64) as usize;
    let c_hi = (w as i64).saturating_sub(x0).clamp(0, crop as i64) as usize;
    let mut row = vec![0u8; c_hi.saturating_sub(c_lo) * 4];
    for r in 0..crop {
        let y = y0.saturating_add(r as i64);
        if y < 0 || y >= h as i64 || c_lo >= c_hi {
            continue;
        }
        read((y as usize * w + (x0 + c_lo as i64) as usize) * 4, &mut row);
        let dst = &mut out[(r * crop + c_lo) * 3..(r * crop + c_hi) * 3];
        for (d, s) in dst.chunks_exact_mut(3).zip(row.chunks_exact(4)) {
            d.copy_from_slice(&s[..3]);
        }
    }
    Ok(())
}

/// What a prediction returns, in pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The policy's path `p_1..p_P`: one point per frame after the last pushed one.
    pub positions: Vec<PixelPoint>,
    /// The test-time guidance `g_0..g_{P-1}` the policy was conditioned on: the
    /// bundle's extrapolator on the observed points (the "baseline" path).
    pub goals: Vec<PixelPoint>,
}

/// The heap parts a [`Stream`] borrows, owned through raw pointers so that the stream
/// can live beside them (a self-referential value). Freed in [`Predictor`]'s `Drop`,
/// after the stream.
struct Owned {
    bundle: NonNull<Bundle>,
    model: NonNull<Model<'static>>,
    memory: NonNull<[f32]>,
}

impl Owned {
    /// Takes ownership of a verified bundle and opens its native model.
    fn new(bundle: Bundle, stream_len: impl FnOnce(&Model<'_>) -> usize) -> Result<Self, Error> {
        let bundle = NonNull::from(Box::leak(Box::new(bundle)));
        // SAFETY: `bundle` came from `Box::leak` just above and is freed only by `free`,
        // after everything that borrows it.
        let model = match unsafe { bundle.as_ref() }.native() {
            Ok(m) => m,
            Err(e) => {
                // SAFETY: nothing borrows the bundle yet; it was leaked from a Box above.
                drop(unsafe { Box::from_raw(bundle.as_ptr()) });
                return Err(e.into());
            }
        };
        let len = stream_len(&model);
        let model = NonNull::from(Box::leak(Box::new(model)));
        let memory = NonNull::from(Box::leak(vec![0.0f32; len].into_boxed_slice()));
        Ok(Self {
            bundle,
            model,
            memory,
        })
    }

    /// Frees the three allocations, model and memory before the bundle they borrow.
    ///
    /// # Safety
    /// Nothing may use a reference into them afterwards, and `free` runs once.
    unsafe fn free(&mut self) {
        // SAFETY: each pointer came from `Box::leak` in `new`; the caller guarantees no
        // later use and a single call.
        unsafe {
            drop(Box::from_raw(self.memory.as_ptr()));
            drop(Box::from_raw(self.model.as_ptr()));
            drop(Box::from_raw(self.bundle.as_ptr()));
        }
    }
}

/// A verified bundle's model taking one frame at a time ([module docs](self)).
///
/// ```
/// use sutureformer_wasm::{embedded, predictor::Predictor};
/// let mut p = Predictor::new(embedded::bundle()?, None)?;
/// let (w, h) = (320, 240);
/// let frame = vec![128u8; w * h * 4];
/// for t in 0..3 {
///     p.push_rgba(&frame, w as u32, h as u32, 100.0 + 10.0 * t as f64, 120.0, 1.0)?;
/// }
/// let prediction = p.predict(5)?;
/// assert_eq!(prediction.positions.len(), 5);
/// # Ok::<(), sutureformer_wasm::Error>(())
/// ```
pub struct Predictor {
    /// The stream of a `causal` model (`None` for `window` models). It borrows `owned`:
    /// dropped by hand in `Drop`, before `owned` is freed.
    stream: ManuallyDrop<Option<Stream<'static, 'static, 'static>>>,
    owned: Owned,
    capacity: usize,
    frame: Option<FrameSize>,
    points: Vec<(i64, i64)>,
    confidence: Vec<f32>,
    coords: Vec<Point>,
    /// RGB crops (`3 S²` CHW bytes each) of every frame, kept for `window` models.
    crops: Vec<u8>,
    window: Vec<u8>,
    chw: Vec<u8>,
    observation: Vec<f32>,
    scratch: Vec<f32>,
}

impl core::fmt::Debug for Predictor {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Predictor")
            .field("name", &self.bundle().manifest().name)
            .field("frames", &self.len())
            .field("capacity", &self.capacity)
            .finish_non_exhaustive()
    }
}

impl Drop for Predictor {
    fn drop(&mut self) {
        // SAFETY: the stream (the only borrower of `owned`) is dropped first and never
        // used again; `free` runs once, here.
        unsafe {
            ManuallyDrop::drop(&mut self.stream);
            self.owned.free();
        }
    }
}

impl Predictor {
    /// A predictor for a verified bundle, holding up to `capacity` frames (default and
    /// maximum: the model's position table, `max_len`).
    pub fn new(bundle: Bundle, capacity: Option<usize>) -> Result<Self, Error> {
        let mut cap = 0usize;
        let owned = Owned::new(bundle, |model| {
            let max = model.architecture().max_len;
            cap = capacity.unwrap_or(max);
            if model.guidance() == GuidanceMode::Causal {
                model.stream_len(cap.min(max))
            } else {
                0
            }
        })?;
        // From here on `owned` is freed by `Predictor`'s Drop, also on the errors below.
        let mut p = Self {
            stream: ManuallyDrop::new(None),
            owned,
            capacity: cap,
            frame: None,
            points: Vec::new(),
            confidence: Vec::new(),
            coords: Vec::new(),
            crops: Vec::new(),
            window: Vec::new(),
            chw: Vec::new(),
            observation: Vec::new(),
            scratch: Vec::new(),
        };
        // SAFETY: `owned.model` lives as long as `p`.
        let model: &Model<'static> = unsafe { p.owned.model.as_ref() };
        let max = model.architecture().max_len;
        if cap == 0 || cap > max {
            return Err(Error::argument(
                "capacity",
                format!("{cap} frames; this model holds 1..={max}"),
            ));
        }
        let s = model.crop();
        let scratch = if model.guidance() == GuidanceMode::Causal {
            model.step_scratch_len()
        } else {
            model.scratch_len(cap)
        };
        p.window = vec![0; 3 * s * s];
        p.chw = vec![0; 3 * s * s];
        p.observation = vec![0.0; model.frame_len()];
        p.scratch = vec![0.0; scratch];
        if model.guidance() == GuidanceMode::Causal {
            // SAFETY: `model` and `memory` live in `owned` until the stream is dropped
            // (Drop drops the stream first); nothing else touches `memory`.
            let (model, memory) =
                unsafe { (p.owned.model.as_ref(), &mut *p.owned.memory.as_ptr()) };
            let stream = Stream::new(model, cap, memory).during("opening the model's stream")?;
            *p.stream = Some(stream);
        }
        Ok(p)
    }

    /// The verified bundle.
    pub fn bundle(&self) -> &Bundle {
        // SAFETY: `owned.bundle` lives as long as `self`.
        unsafe { self.owned.bundle.as_ref() }
    }

    /// The native model.
    pub fn model(&self) -> &Model<'static> {
        // SAFETY: `owned.model` lives as long as `self`.
        unsafe { self.owned.model.as_ref() }
    }

    /// Frames pushed since the last [`reset`](Self::reset).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The most frames a clip may push.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The frame size of the current clip (set by its first frame).
    pub fn frame_size(&self) -> Option<FrameSize> {
        self.frame
    }

    /// Forgets every frame: the next push starts a new clip (of any frame size).
    pub fn reset(&mut self) -> Result<(), Error> {
        if let Some(stream) = self.stream.as_mut() {
            stream.rewind(0).during("rewinding the stream")?;
        }
        self.frame = None;
        self.points.clear();
        self.confidence.clear();
        self.coords.clear();
        self.crops.clear();
        Ok(())
    }

    /// Pushes the next frame (RGBA, `width × height × 4` bytes) whose needle tip is at
    /// pixel `(x, y)` with annotation `confidence` in `[0, 1]` (1 on keyframes).
    pub fn push_rgba(
        &mut self,
        rgba: &[u8],
        width: u32,
        height: u32,
        x: f64,
        y: f64,
        confidence: f64,
    ) -> Result<(), Error> {
        self.push_rgba_rows(rgba.len(), width, height, x, y, confidence, |at, row| {
            row.copy_from_slice(&rgba[at..at + row.len()]);
        })
    }

    /// [`push_rgba`](Self::push_rgba) from a frame of `len` bytes read row by row
    /// through `read` (see [`rgba_window_rows`]): the JS API's path, which copies only
    /// the crop window out of the page's typed array.
    #[allow(clippy::too_many_arguments)]
    pub fn push_rgba_rows(
        &mut self,
        len: usize,
        width: u32,
        height: u32,
        x: f64,
        y: f64,
        confidence: f64,
        read: impl FnMut(usize, &mut [u8]),
    ) -> Result<(), Error> {
        let frame = self.check_push(width, height, confidence)?;
        let (px, py) = tip_pixel(frame, x, y)?;
        let s = self.model().crop();
        rgba_window_rows(len, frame, px, py, s, &mut self.window, read)?;
        self.push_crop(frame, px, py, confidence)
    }

    /// Pushes the next frame from the `S×S` RGB window (HWC, `S = cropSize`) centred on
    /// its tip pixel `(x, y)` of a `width × height` frame — what [`push_rgba`](Self::push_rgba)
    /// cuts out of a full frame — for a source that renders only the window (the
    /// synthetic clip's [`crate::clip::SynthClip::render_window`]).
    #[allow(clippy::too_many_arguments)]
    pub fn push_window(
        &mut self,
        window: &[u8],
        width: u32,
        height: u32,
        x: i64,
        y: i64,
        confidence: f64,
    ) -> Result<(), Error> {
        let frame = self.check_push(width, height, confidence)?;
        if frame.clamp_int(x, y) != (x, y) {
            return Err(Error::argument(
                "tip pixel",
                format!("({x}, {y}) is outside the {width}x{height} frame"),
            ));
        }
        let s = self.model().crop();
        if window.len() != 3 * s * s {
            return Err(Error::argument(
                "crop window",
                format!("{} bytes, S*S*3 = {} expected", window.len(), 3 * s * s),
            ));
        }
        self.window.copy_from_slice(window);
        self.push_crop(frame, x, y, confidence)
    }

    /// [`push_window`](Self::push_window) from an RGBA window (`S×S×4`, e.g. a canvas's
    /// `getImageData(x - S/2, y - S/2, S, S)`, whose pixels outside the canvas are
    /// transparent black, as a crop's are 0). Alpha is dropped.
    #[allow(clippy::too_many_arguments)]
    pub fn push_rgba_window(
        &mut self,
        window: &[u8],
        width: u32,
        height: u32,
        x: i64,
        y: i64,
        confidence: f64,
    ) -> Result<(), Error> {
        let s = self.model().crop();
        if window.len() != 4 * s * s {
            return Err(Error::argument(
                "RGBA crop window",
                format!("{} bytes, S*S*4 = {} expected", window.len(), 4 * s * s),
            ));
        }
        let rgb: Vec<u8> = window
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        self.push_window(&rgb, width, height, x, y, confidence)
    }

    /// Checks a frame's size and confidence against the clip and the capacity.
    fn check_push(&self, width: u32, height: u32, confidence: f64) -> Result<FrameSize, Error> {
        let frame = FrameSize::new(width, height).during("frame size")?;
        if let Some(f) = self.frame.filter(|&f| f != frame) {
            return Err(Error::argument(
                "frame size",
                format!(
                    "{width}x{height}, but this clip's frames are {}x{} (reset for a new clip)",
                    f.width(),
                    f.height()
                ),
            ));
        }
        if !(0.0..=1.0).contains(&confidence) {
            return Err(Error::argument(
                "confidence",
                format!("{confidence} is not in [0, 1]"),
            ));
        }
        if self.len() >= self.capacity {
            return Err(Error::argument(
                "frames",
                format!(
                    "this predictor holds {} frames; reset for a new clip",
                    self.capacity
                ),
            ));
        }
        Ok(frame)
    }

    /// Pushes the crop in `self.window` of the frame whose tip pixel is `(px, py)`.
    fn push_crop(
        &mut self,
        frame: FrameSize,
        px: i64,
        py: i64,
        confidence: f64,
    ) -> Result<(), Error> {
        let t = self.len();
        let s = self.model().crop();
        let mode = self.model().guidance();
        observe::window_to_chw(&self.window, s, &mut self.chw).during("crop")?;
        let coord = frame.to_normalized(PixelPoint::new(px as f64, py as f64));
        self.points.push((px, py));
        self.confidence.push(confidence as f32);
        self.coords.push(coord);
        let track = Track {
            points: &self.points,
            confidence: &self.confidence,
        };
        let pushed = match self.stream.as_mut() {
            Some(stream) => {
                observe::observation(&self.chw, track, t, mode, s, &mut self.observation)
                    .and_then(|()| stream.push(&self.observation, coord))
                    .during("streaming the frame")
            }
            None => {
                self.crops.extend_from_slice(&self.chw);
                Ok(())
            }
        };
        if let Err(e) = pushed {
            self.points.pop();
            self.confidence.pop();
            self.coords.pop();
            return Err(e);
        }
        self.frame = Some(frame);
        Ok(())
    }

    /// Predicts the next `n_pred` frames' tip pixels from the frames pushed so far
    /// (method.md §6), with the bundle's guidance source (its extrapolator, or its
    /// kinematic predictor, which reads the keyframes: the frames pushed with confidence
    /// 1, data-format.md §1).
    pub fn predict(&mut self, n_pred: usize) -> Result<Prediction, Error> {
        let frame = self
            .frame
            .ok_or_else(|| Error::argument("predict", "no frame has been pushed"))?;
        if n_pred == 0 || n_pred > MAX_PREDICT {
            return Err(Error::argument(
                "frames to predict",
                format!("{n_pred} (1..={MAX_PREDICT})"),
            ));
        }
        // The guidance first (it borrows the bundle; the rollout below borrows `scratch`).
        let is_keyframe: Vec<bool> = self.confidence.iter().map(|&c| c >= 1.0).collect();
        let mut goals = vec![Point::default(); n_pred];
        self.bundle()
            .guide()?
            .goals(&self.coords, &is_keyframe, frame, &mut goals)
            .during("guidance")?;
        let d = self.model().d_model();
        let mut z = vec![0.0f32; d];
        // SAFETY: `owned.model` lives as long as `self`; `Runtime` below borrows it only
        // within this call.
        let model: &Model<'static> = unsafe { self.owned.model.as_ref() };
        match self.stream.as_ref() {
            Some(stream) => z.copy_from_slice(
                stream
                    .z_ctx()
                    .ok_or_else(|| Error::argument("predict", "the stream is empty"))?,
            ),
            None => {
                let (s, n) = (model.crop(), self.len());
                let fl = model.frame_len();
                let mut images = vec![0.0f32; n * fl];
                let track = Track {
                    points: &self.points,
                    confidence: &self.confidence,
                };
                for t in 0..n {
                    let chw = &self.crops[t * 3 * s * s..][..3 * s * s];
                    observe::observation(
                        chw,
                        track,
                        t,
                        model.guidance(),
                        s,
                        &mut images[t * fl..][..fl],
                    )
                    .during("observation")?;
                }
                model
                    .encode(&images, &self.coords, &mut self.scratch, &mut z)
                    .during("encoding the observation")?;
            }
        }
        let mut positions = vec![Point::default(); n_pred];
        let mut rt = Runtime::new(model, &mut self.scratch);
        let start = *self
            .coords
            .last()
            .ok_or_else(|| Error::argument("predict", "no frame has been pushed"))?;
        rollout_with_goals(&mut rt, &z, start, &goals, &mut positions).during("rollout")?;
        let px = |p: &[Point]| p.iter().map(|&q| frame.to_pixels(q)).collect();
        Ok(Prediction {
            positions: px(&positions),
            goals: px(&goals),
        })
    }

    /// The observed tip pixels pushed so far.
    pub fn observed(&self) -> impl Iterator<Item = PixelPoint> + '_ {
        self.points
            .iter()
            .map(|&(x, y)| PixelPoint::new(x as f64, y as f64))
    }

    /// The name of the bundle's guidance source (an extrapolator or `kinematic`).
    pub fn extrapolator(&self) -> &str {
        self.bundle().guide_name()
    }
}
