//! A bundle's model fed one video frame at a time: core's prediction
//! [`Session`] (crop around the tip point, guidance channel, stream or kept crops,
//! rollout) with the JS API's argument checks and pixel conversions.
//!
//! The predictor owns the verified bundle and a session, which borrows nothing; at each
//! call it opens the model over the bundle's weights from the [`ModelLayout`] taken when
//! the bundle was first opened (zero-copy, no parsing: a few microseconds against a
//! millisecond of a streamed frame), so it needs no `unsafe` to keep a model beside
//! its bytes.

use sutureformer_bundle::Bundle;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::model::{Model, ModelLayout};
use sutureformer_core::observe::Pixels;
use sutureformer_core::session::{Session, Tip};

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

/// What a prediction returns, in pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The policy's path `p_1..p_P`: one point per frame after the last pushed one.
    pub positions: Vec<PixelPoint>,
    /// The test-time guidance `g_0..g_{P-1}` the policy was conditioned on: the
    /// bundle's extrapolator on the observed points (the "baseline" path).
    pub goals: Vec<PixelPoint>,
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
    bundle: Bundle,
    /// Where the bundle's weights hold the model's tensors.
    layout: ModelLayout,
    session: Session,
}

impl core::fmt::Debug for Predictor {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Predictor")
            .field("name", &self.bundle.manifest().name)
            .field("frames", &self.len())
            .field("capacity", &self.capacity())
            .finish_non_exhaustive()
    }
}

impl Predictor {
    /// A predictor for a verified bundle, holding up to `capacity` frames (default and
    /// maximum: the model's position table, `max_len`).
    pub fn new(bundle: Bundle, capacity: Option<usize>) -> Result<Self, Error> {
        let model = bundle.native()?;
        let max = model.architecture().max_len;
        let cap = capacity.unwrap_or(max);
        if cap == 0 || cap > max {
            return Err(Error::argument(
                "capacity",
                format!("{cap} frames; this model holds 1..={max}"),
            ));
        }
        let layout = model
            .layout(bundle.weights())
            .during("laying out the model")?;
        let session = Session::new(&model, cap).during("opening the model's stream")?;
        Ok(Self {
            bundle,
            layout,
            session,
        })
    }

    /// The verified bundle.
    pub fn bundle(&self) -> &Bundle {
        &self.bundle
    }

    /// What the native model is: its architecture, crop size, guidance mode and
    /// observation stride (its layout in the bundle's weights).
    pub fn model(&self) -> &ModelLayout {
        &self.layout
    }

    /// Frames pushed since the last [`reset`](Self::reset).
    pub fn len(&self) -> usize {
        self.session.len()
    }

    /// Whether no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.session.is_empty()
    }

    /// The most frames a clip may push.
    pub fn capacity(&self) -> usize {
        self.session.capacity()
    }

    /// The frame size of the current clip (set by its first frame).
    pub fn frame_size(&self) -> Option<FrameSize> {
        self.session.frame_size()
    }

    /// Forgets every frame: the next push starts a new clip (of any frame size). Never
    /// fails (the JS API's `reset` may throw; this one does not).
    pub fn reset(&mut self) -> Result<(), Error> {
        self.session.reset();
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

    /// [`push_rgba`](Self::push_rgba) from a frame of `len` bytes read through `read`
    /// (core's [`sutureformer_core::observe::crop_rgba_rows`]: `read(at, bytes)` fills
    /// `bytes` with the frame's bytes `at ..`): the JS API's path, which copies only the
    /// crop window out of the page's typed array.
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
        let model = open(&self.layout, &self.bundle)?;
        let tip = tip(px, py, confidence);
        self.session
            .push_rgba_rows(&model, frame, tip, len, read)
            .during("streaming the frame")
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
        self.push_pixels(Pixels::RgbWindow(window), width, height, x, y, confidence)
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
        self.push_pixels(Pixels::RgbaWindow(window), width, height, x, y, confidence)
    }

    /// Pushes a window centred on tip pixel `(x, y)`, which must lie in the frame.
    fn push_pixels(
        &mut self,
        pixels: Pixels<'_>,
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
        let model = open(&self.layout, &self.bundle)?;
        self.session
            .push(&model, frame, tip(x, y, confidence), pixels)
            .during("streaming the frame")
    }

    /// Checks a frame's size and confidence against the clip and the capacity (the
    /// session checks them too; these are the JS API's messages).
    fn check_push(&self, width: u32, height: u32, confidence: f64) -> Result<FrameSize, Error> {
        let frame = FrameSize::new(width, height).during("frame size")?;
        if let Some(f) = self.frame_size().filter(|&f| f != frame) {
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
        if self.len() >= self.capacity() {
            return Err(Error::argument(
                "frames",
                format!(
                    "this predictor holds {} frames; reset for a new clip",
                    self.capacity()
                ),
            ));
        }
        Ok(frame)
    }

    /// Predicts the next `n_pred` frames' tip pixels from the frames pushed so far
    /// (method.md §6), with the bundle's guidance source (its extrapolator, or its
    /// kinematic predictor, which reads the keyframes: the frames pushed with confidence
    /// 1, data-format.md §1).
    pub fn predict(&mut self, n_pred: usize) -> Result<Prediction, Error> {
        let frame = self
            .frame_size()
            .ok_or_else(|| Error::argument("predict", "no frame has been pushed"))?;
        if n_pred == 0 || n_pred > MAX_PREDICT {
            return Err(Error::argument(
                "frames to predict",
                format!("{n_pred} (1..={MAX_PREDICT})"),
            ));
        }
        let mut goals = vec![Point::default(); n_pred];
        let mut positions = vec![Point::default(); n_pred];
        let guide = self.bundle.guide()?;
        let model = open(&self.layout, &self.bundle)?;
        self.session
            .predict(&model, &guide, &mut goals, &mut positions)
            .during("predicting")?;
        let px = |p: &[Point]| p.iter().map(|&q| frame.to_pixels(q)).collect();
        Ok(Prediction {
            positions: px(&positions),
            goals: px(&goals),
        })
    }

    /// The observed tip pixels pushed so far.
    pub fn observed(&self) -> impl Iterator<Item = PixelPoint> + '_ {
        self.session
            .points()
            .iter()
            .map(|&(x, y)| PixelPoint::new(x as f64, y as f64))
    }

    /// The name of the bundle's guidance source (an extrapolator or `kinematic`).
    pub fn extrapolator(&self) -> &str {
        self.bundle.guide_name()
    }
}

/// The native model over the bundle's weights, opened from its layout (no parsing, no
/// copy of the weights).
fn open<'b>(layout: &ModelLayout, bundle: &'b Bundle) -> Result<Model<'b>, Error> {
    layout.open(bundle.weights()).during("opening the model")
}

/// The session's tip of a pushed frame: a keyframe when its confidence is 1
/// (data-format.md §1).
fn tip(x: i64, y: i64, confidence: f64) -> Tip {
    let confidence = confidence as f32;
    Tip {
        x,
        y,
        confidence,
        is_keyframe: confidence >= 1.0,
    }
}
