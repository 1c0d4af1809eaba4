//! One streaming prediction: a clip's frames pushed one at a time with their needle-tip
//! points, and a prediction of the path ahead whenever it is asked for (method.md §6).
//!
//! A [`Session`] owns everything a clip accumulates — the observed track (tip pixels,
//! confidences, keyframe flags, normalised coordinates), the newest crop, the stream
//! memory with its [`StreamState`], and the policy's scratch — and borrows nothing. The
//! [`Model`] and the [`Guide`] come with each call, so a front end can hold the model's
//! bytes beside a session and open the model (cheaply, zero-copy) when it needs it.
//!
//! - A `causal` model streams: each push crops the frame around its tip, draws its
//!   guidance channel and pushes it into the stream (one CNN pass and `O(T)` attention);
//!   a prediction reads the stream's `z_ctx`.
//! - A `window` model cannot (every frame's guidance changes as points arrive): each push
//!   keeps the frame's crop, and a prediction encodes the whole observation — the same
//!   code as [`Model::encode`], frame by frame over the stream memory, so no buffer of
//!   `T` observations is needed.
//!
//! Either way the prediction equals, bit for bit, [`crate::rollout::predict`] on the
//! observations of the frames so far. Allocation happens in [`Session::new`] only, except
//! that a `window` session's store of crops grows as frames arrive (`3 S²` bytes each).
//!
//! ```no_run
//! use sutureformer_core::geometry::{FrameSize, Point};
//! use sutureformer_core::guide::Guide;
//! use sutureformer_core::model::Model;
//! use sutureformer_core::observe::Pixels;
//! use sutureformer_core::session::{Session, Tip};
//! # fn run(model: &Model<'_>, guide: &Guide<'_>, rgb: &[u8]) -> sutureformer_core::Result<()> {
//! let frame = FrameSize::new(320, 240)?;
//! let mut session = Session::new(model, 64)?;
//! let tip = Tip { x: 160, y: 120, confidence: 1.0, is_keyframe: true };
//! session.push(model, frame, tip, Pixels::Rgb(rgb))?;
//! let (mut goals, mut path) = ([Point::default(); 8], [Point::default(); 8]);
//! session.predict(model, guide, &mut goals, &mut path)?;
//! # Ok(()) }
//! ```

use alloc::vec;
use alloc::vec::Vec;

use crate::geometry::{FrameSize, PixelPoint, Point};
use crate::guide::Guide;
use crate::model::{Architecture, Model, Runtime, StreamState, kept_frame};
use crate::observe::{self, GuidanceMode, Pixels, Track};
use crate::rollout::rollout_with_goals;
use crate::{Error, Result};

/// The needle tip of one pushed frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tip {
    /// The tip's pixel column (inside the frame): the crop's centre.
    pub x: i64,
    /// The tip's pixel row (inside the frame).
    pub y: i64,
    /// The point's annotation confidence in `[0, 1]` (1 on keyframes; the guidance
    /// channel draws it, method.md §4).
    pub confidence: f32,
    /// Whether the frame is a keyframe, an expert-annotated point (kinematic guidance
    /// reads the keyframes' timing; the extrapolators ignore it).
    pub is_keyframe: bool,
}

/// A model's frames pushed one at a time and predictions from them ([module docs](self)).
#[derive(Debug, Clone)]
pub struct Session {
    /// The shape of the model the session was made for (checked at every call).
    arch: Architecture,
    crop: usize,
    stride: usize,
    mode: GuidanceMode,
    capacity: usize,
    /// The clip's frame size, set by its first frame.
    frame: Option<FrameSize>,
    points: Vec<(i64, i64)>,
    confidence: Vec<f32>,
    is_keyframe: Vec<bool>,
    coords: Vec<Point>,
    /// The newest frame's RGB crop, `3 S²` CHW bytes.
    chw: Vec<u8>,
    /// Every frame's crop, for a `window` model.
    crops: Vec<u8>,
    /// One observation, `4 S²` values.
    observation: Vec<f32>,
    /// The stream memory ([`Model::stream_len`]`(capacity)`); a `window` model encodes
    /// in it at each prediction.
    memory: Vec<f32>,
    /// The stream of a `causal` model (`None` for `window`).
    stream: Option<StreamState>,
    /// The policy's scratch ([`Model::step_scratch_len`]).
    scratch: Vec<f32>,
}

/// The error of a model of another shape than the session's.
const OTHER_MODEL: Error = Error::Unsupported {
    what: "a session with a model of another shape than the one it was made for",
};

/// The error of a prediction before any frame.
const NO_FRAME: Error = Error::TooFew {
    what: "session frames",
    needed: 1,
    found: 0,
};

impl Session {
    /// An empty session of `model` for up to `capacity` frames (`1..=max_len`, the
    /// position table's rows). Allocates every buffer the pushes and predictions use.
    pub fn new(model: &Model<'_>, capacity: usize) -> Result<Self> {
        let max = model.architecture().max_len;
        if capacity == 0 {
            return Err(Error::OutOfRange {
                what: "session capacity (1..=max_len frames)",
                index: 0,
                value: 0.0,
            });
        }
        if capacity > max {
            return Err(Error::CapacityExceeded {
                what: "observed frames (position table rows)",
                capacity: max,
                requested: capacity,
            });
        }
        let s = model.crop();
        let mut memory = vec![0.0; model.stream_len(capacity)];
        let stream = match model.guidance() {
            GuidanceMode::Causal => Some(StreamState::new(model, capacity, &mut memory)?),
            GuidanceMode::Window => None,
        };
        Ok(Self {
            arch: *model.architecture(),
            crop: s,
            stride: model.obs_stride(),
            mode: model.guidance(),
            capacity,
            frame: None,
            points: Vec::with_capacity(capacity),
            confidence: Vec::with_capacity(capacity),
            is_keyframe: Vec::with_capacity(capacity),
            coords: Vec::with_capacity(capacity),
            chw: vec![0; 3 * s * s],
            crops: Vec::new(),
            observation: vec![0.0; model.frame_len()],
            memory,
            stream,
            scratch: vec![0.0; model.step_scratch_len()],
        })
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

    /// The model's guidance mode: `causal` sessions stream, `window` ones encode at each
    /// prediction.
    pub fn guidance(&self) -> GuidanceMode {
        self.mode
    }

    /// The model's crop size `S`.
    pub fn crop(&self) -> usize {
        self.crop
    }

    /// The tip pixels pushed so far.
    pub fn points(&self) -> &[(i64, i64)] {
        &self.points
    }

    /// Their confidences.
    pub fn confidence(&self) -> &[f32] {
        &self.confidence
    }

    /// Their keyframe flags.
    pub fn is_keyframe(&self) -> &[bool] {
        &self.is_keyframe
    }

    /// Their normalised coordinates (what the model and the guidance see).
    pub fn coords(&self) -> &[Point] {
        &self.coords
    }

    /// Forgets every frame: the next push starts a new clip (of any frame size).
    pub fn reset(&mut self) {
        if let Some(stream) = self.stream.as_mut() {
            stream.clear();
        }
        self.frame = None;
        self.points.clear();
        self.confidence.clear();
        self.is_keyframe.clear();
        self.coords.clear();
        self.crops.clear();
    }

    /// Pushes the next frame of the clip: a frame of `frame` size whose needle tip is
    /// `tip`, with its pixels in any form of [`Pixels`] (the windows and the crop centred
    /// on the tip). A failed push leaves the session as it was.
    pub fn push(
        &mut self,
        model: &Model<'_>,
        frame: FrameSize,
        tip: Tip,
        pixels: Pixels<'_>,
    ) -> Result<()> {
        self.check_push(model, frame, tip)?;
        pixels.crop(frame, tip.x, tip.y, self.crop, &mut self.chw)?;
        self.push_crop(model, frame, tip)
    }

    /// [`push`](Self::push) of a whole RGBA frame of `len` bytes that is not in this
    /// memory (a JS typed array), read through `read` as [`observe::crop_rgba_rows`]
    /// reads it: only the crop's pixels.
    pub fn push_rgba_rows(
        &mut self,
        model: &Model<'_>,
        frame: FrameSize,
        tip: Tip,
        len: usize,
        read: impl FnMut(usize, &mut [u8]),
    ) -> Result<()> {
        self.check_push(model, frame, tip)?;
        observe::crop_rgba_rows(len, frame, tip.x, tip.y, self.crop, &mut self.chw, read)?;
        self.push_crop(model, frame, tip)
    }

    /// Refuses another model's shape.
    fn check_model(&self, model: &Model<'_>) -> Result<()> {
        let same = *model.architecture() == self.arch
            && model.crop() == self.crop
            && model.obs_stride() == self.stride
            && model.guidance() == self.mode;
        if same { Ok(()) } else { Err(OTHER_MODEL) }
    }

    /// Checks the model, the capacity, the frame size and the tip of a push.
    fn check_push(&self, model: &Model<'_>, frame: FrameSize, tip: Tip) -> Result<()> {
        self.check_model(model)?;
        if self.len() >= self.capacity {
            return Err(Error::CapacityExceeded {
                what: "session frames (reset for a new clip)",
                capacity: self.capacity,
                requested: self.len() + 1,
            });
        }
        if let Some(clip) = self.frame.filter(|&f| f != frame) {
            let (index, value) = if clip.width() != frame.width() {
                (0, frame.width())
            } else {
                (1, frame.height())
            };
            return Err(Error::OutOfRange {
                what: "frame size (not the clip's; reset for a new clip)",
                index,
                value: f64::from(value),
            });
        }
        let (cx, cy) = frame.clamp_int(tip.x, tip.y);
        if (cx, cy) != (tip.x, tip.y) {
            let (index, value) = if cx != tip.x { (0, tip.x) } else { (1, tip.y) };
            return Err(Error::OutOfRange {
                what: "tip pixel (inside the frame)",
                index,
                value: value as f64,
            });
        }
        if !tip.confidence.is_finite() {
            return Err(Error::NonFinite {
                what: "tip confidence",
                index: 0,
            });
        }
        if !(0.0..=1.0).contains(&tip.confidence) {
            return Err(Error::OutOfRange {
                what: "tip confidence (0..=1)",
                index: 0,
                value: f64::from(tip.confidence),
            });
        }
        Ok(())
    }

    /// Pushes the checked frame whose crop is in `self.chw`.
    fn push_crop(&mut self, model: &Model<'_>, frame: FrameSize, tip: Tip) -> Result<()> {
        let t = self.len();
        let coord = frame.to_normalized(PixelPoint::new(tip.x as f64, tip.y as f64));
        self.points.push((tip.x, tip.y));
        self.confidence.push(tip.confidence);
        self.is_keyframe.push(tip.is_keyframe);
        self.coords.push(coord);
        let pushed = match self.stream.as_mut() {
            Some(stream) => {
                let track = Track {
                    points: &self.points,
                    confidence: &self.confidence,
                };
                observe::observation(
                    &self.chw,
                    track,
                    t,
                    self.mode,
                    self.crop,
                    &mut self.observation,
                )
                .and_then(|()| stream.push(model, &mut self.memory, &self.observation, coord))
            }
            None => {
                self.crops.extend_from_slice(&self.chw);
                Ok(())
            }
        };
        if let Err(e) = pushed {
            self.points.pop();
            self.confidence.pop();
            self.is_keyframe.pop();
            self.coords.pop();
            return Err(e);
        }
        self.frame = Some(frame);
        Ok(())
    }

    /// Predicts the `P = positions.len()` frames after the last pushed one (method.md
    /// §6): `goals` (`P` points) receives `guide`'s guidance on the observed track and
    /// `positions` the policy's path `p_1..p_P`, normalised (convert with the clip's
    /// [`FrameSize::to_pixels`]). Never allocates.
    pub fn predict(
        &mut self,
        model: &Model<'_>,
        guide: &Guide<'_>,
        goals: &mut [Point],
        positions: &mut [Point],
    ) -> Result<()> {
        self.check_model(model)?;
        let (Some(frame), Some(&start)) = (self.frame, self.coords.last()) else {
            return Err(NO_FRAME);
        };
        if goals.len() != positions.len() {
            return Err(Error::LengthMismatch {
                what: "goals vs positions",
                expected: positions.len(),
                found: goals.len(),
            });
        }
        guide.goals(&self.coords, &self.is_keyframe, frame, goals)?;
        let state = match self.stream {
            Some(stream) => stream,
            None => self.encode_window(model)?,
        };
        let z = state.z_ctx(&self.memory).ok_or(NO_FRAME)?;
        let mut policy = Runtime::new(model, &mut self.scratch);
        rollout_with_goals(&mut policy, z, start, goals, positions)
    }

    /// Encodes the observation of a `window` model (every frame's guidance drawing every
    /// point) in the stream memory, as [`Model::encode`] does: the kept frames of the
    /// model's stride, one at a time.
    fn encode_window(&mut self, model: &Model<'_>) -> Result<StreamState> {
        let n = self.len();
        let plane = 3 * self.crop * self.crop;
        let mut state = StreamState::open(model, n, &mut self.memory)?;
        let track = Track {
            points: &self.points,
            confidence: &self.confidence,
        };
        for (k, &coord) in self.coords.iter().enumerate() {
            if !kept_frame(k, n, self.stride) {
                continue;
            }
            let chw = self
                .crops
                .get(k * plane..(k + 1) * plane)
                .ok_or(Error::TooFew {
                    what: "kept crops",
                    needed: (k + 1) * plane,
                    found: self.crops.len(),
                })?;
            observe::observation(chw, track, k, self.mode, self.crop, &mut self.observation)?;
            state.push_at(model, &mut self.memory, k, &self.observation, coord)?;
        }
        Ok(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::extrapolate::Extrapolator;
    use crate::kinematic::Kinematic;
    use crate::rollout;

    const W: u32 = 96;
    const H: u32 = 72;
    const N: usize = 7;

    /// A golden bundle's weights (their metadata state the guidance mode and the stride)
    /// as a model with the bundle's `δ_max`.
    fn golden(name: &str) -> Model<'static> {
        let (bytes, delta): (&'static [u8], f32) = match name {
            "student-causal" => (
                include_bytes!("../../tests/golden/student-causal/weights.safetensors"),
                0.07,
            ),
            "student-causal-s3" => (
                include_bytes!("../../tests/golden/student-causal-s3/weights.safetensors"),
                0.07,
            ),
            "student-window" => (
                include_bytes!("../../tests/golden/student-window/weights.safetensors"),
                0.07,
            ),
            "student-causal-kinematic" => (
                include_bytes!("../../tests/golden/student-causal-kinematic/weights.safetensors"),
                0.05,
            ),
            _ => panic!("no golden bundle {name}"),
        };
        Model::from_safetensors(bytes, delta).unwrap()
    }

    fn kinematic() -> Guide<'static> {
        Guide::Kinematic(
            Kinematic::from_safetensors(include_bytes!(
                "../../tests/golden/student-causal-kinematic/kinematic.safetensors"
            ))
            .unwrap(),
        )
    }

    fn frame_size() -> FrameSize {
        FrameSize::new(W, H).unwrap()
    }

    /// Frame `t`'s tip: an arc, a keyframe every third frame, densification-like
    /// confidences between (not multiples of 1/255).
    fn tip(t: usize) -> Tip {
        let k = t as i64;
        let is_keyframe = t.is_multiple_of(3);
        Tip {
            x: 20 + 9 * k,
            y: 50 - 5 * k + k * k / 2,
            confidence: if is_keyframe { 1.0 } else { 0.637 },
            is_keyframe,
        }
    }

    /// Frame `t` as RGB: a texture drifting with `t` and a bright disc at the tip.
    fn rgb(t: usize) -> Vec<u8> {
        let Tip { x: tx, y: ty, .. } = tip(t);
        let mut out = vec![0u8; (W * H * 3) as usize];
        for (i, px) in out.chunks_exact_mut(3).enumerate() {
            let (x, y) = ((i as u32 % W) as i64, (i as u32 / W) as i64);
            let v = ((x * 7 + y * 13 + t as i64 * 5) % 97) as u8;
            let near = (x - tx).pow(2) + (y - ty).pow(2) <= 9;
            px.copy_from_slice(&if near {
                [250, 250, 240]
            } else {
                [120 + v, 40 + v / 2, 50 + v % 31]
            });
        }
        out
    }

    /// The prediction of `n` frames after frames `0..=t`, independently of the session:
    /// each frame cropped, its observation drawn from the whole prefix, and
    /// `rollout::predict` (a full encode) on it.
    fn reference(model: &Model<'_>, guide: &Guide<'_>, t: usize, n: usize) -> [Vec<Point>; 2] {
        let (s, fl, size) = (model.crop(), model.frame_len(), frame_size());
        let tips: Vec<Tip> = (0..=t).map(tip).collect();
        let points: Vec<(i64, i64)> = tips.iter().map(|p| (p.x, p.y)).collect();
        let confidence: Vec<f32> = tips.iter().map(|p| p.confidence).collect();
        let is_keyframe: Vec<bool> = tips.iter().map(|p| p.is_keyframe).collect();
        let coords: Vec<Point> = points
            .iter()
            .map(|&(x, y)| size.to_normalized(PixelPoint::new(x as f64, y as f64)))
            .collect();
        let track = Track {
            points: &points,
            confidence: &confidence,
        };
        let mut images = vec![0.0f32; (t + 1) * fl];
        let mut crop = vec![0u8; 3 * s * s];
        for (k, image) in images.chunks_exact_mut(fl).enumerate() {
            let (x, y) = points[k];
            observe::crop_rgb(&rgb(k), size, x, y, s, &mut crop).unwrap();
            observe::observation(&crop, track, k, model.guidance(), s, image).unwrap();
        }
        let mut scratch = vec![0.0; model.scratch_len(t + 1)];
        let mut z = vec![0.0; model.d_model()];
        let (mut goals, mut path) = (vec![Point::default(); n], vec![Point::default(); n]);
        rollout::predict(
            &mut Runtime::new(model, &mut scratch),
            &images,
            &coords,
            &is_keyframe,
            size,
            guide,
            &mut z,
            &mut goals,
            &mut path,
        )
        .unwrap();
        [goals, path]
    }

    fn bits(v: &[Point]) -> Vec<(u32, u32)> {
        v.iter().map(|p| (p.x.to_bits(), p.y.to_bits())).collect()
    }

    /// Pushes the clip and predicts after every frame; returns each prediction.
    fn run(session: &mut Session, model: &Model<'_>, guide: &Guide<'_>) -> Vec<[Vec<Point>; 2]> {
        (0..N)
            .map(|t| {
                let frame = rgb(t);
                session
                    .push(model, frame_size(), tip(t), Pixels::Rgb(&frame))
                    .unwrap();
                let n = N - t;
                let (mut goals, mut path) = (vec![Point::default(); n], vec![Point::default(); n]);
                session
                    .predict(model, guide, &mut goals, &mut path)
                    .unwrap();
                [goals, path]
            })
            .collect()
    }

    #[test]
    fn predictions_equal_a_full_recompute_bit_for_bit() {
        let quadratic = Guide::Extrapolator(Extrapolator::Quadratic);
        let kinematic = kinematic();
        let cases = [
            ("student-causal", &quadratic),
            ("student-causal-s3", &quadratic),
            ("student-window", &quadratic),
            ("student-causal-kinematic", &kinematic),
        ];
        for (name, guide) in cases {
            let model = golden(name);
            let mut session = Session::new(&model, N).unwrap();
            assert_eq!(session.guidance(), model.guidance());
            for (t, [goals, path]) in run(&mut session, &model, guide).iter().enumerate() {
                let [want_goals, want_path] = reference(&model, guide, t, N - t);
                assert_eq!(bits(goals), bits(&want_goals), "{name} frame {t}: goals");
                assert_eq!(bits(path), bits(&want_path), "{name} frame {t}: path");
            }
            assert_eq!(session.len(), N);
            assert_eq!(session.is_keyframe()[3], tip(3).is_keyframe);
            assert_eq!(session.points()[2], (tip(2).x, tip(2).y));
        }
    }

    #[test]
    fn a_reset_session_repeats_itself_and_takes_another_frame_size() {
        let guide = Guide::Extrapolator(Extrapolator::Quadratic);
        for name in ["student-causal-s3", "student-window"] {
            let model = golden(name);
            let mut session = Session::new(&model, N).unwrap();
            let first = run(&mut session, &model, &guide);
            session.reset();
            assert!(session.is_empty() && session.frame_size().is_none());
            assert_eq!(run(&mut session, &model, &guide), first, "{name}");
            session.reset();
            let small = FrameSize::new(8, 6).unwrap();
            let black = [0u8; 8 * 6 * 3];
            let t = Tip {
                x: 7,
                y: 5,
                ..tip(0)
            };
            session.push(&model, small, t, Pixels::Rgb(&black)).unwrap();
            assert_eq!(session.frame_size(), Some(small));
        }
    }

    #[test]
    fn bad_inputs_are_typed_errors_that_leave_the_session_as_it_was() {
        let model = golden("student-causal");
        let guide = Guide::Extrapolator(Extrapolator::Hold);
        let size = frame_size();
        let frame = rgb(0);
        let mut session = Session::new(&model, 2).unwrap();
        let (mut goals, mut path) = ([Point::default(); 3], [Point::default(); 3]);
        assert_eq!(
            session.predict(&model, &guide, &mut goals, &mut path),
            Err(NO_FRAME)
        );
        let push =
            |s: &mut Session, tip: Tip, pixels: Pixels<'_>| s.push(&model, size, tip, pixels);
        assert!(matches!(
            push(&mut session, tip(0), Pixels::Rgb(&frame[1..])),
            Err(Error::LengthMismatch { .. })
        ));
        assert!(matches!(
            push(&mut session, tip(0), Pixels::Crop(&frame[..10])),
            Err(Error::LengthMismatch { .. })
        ));
        let nan = Tip {
            confidence: f32::NAN,
            ..tip(0)
        };
        assert!(matches!(
            push(&mut session, nan, Pixels::Rgb(&frame)),
            Err(Error::NonFinite { .. })
        ));
        let high = Tip {
            confidence: 1.5,
            ..tip(0)
        };
        assert!(matches!(
            push(&mut session, high, Pixels::Rgb(&frame)),
            Err(Error::OutOfRange { .. })
        ));
        let outside = Tip { x: -1, ..tip(0) };
        assert!(matches!(
            push(&mut session, outside, Pixels::Rgb(&frame)),
            Err(Error::OutOfRange { index: 0, .. })
        ));
        let below = Tip {
            y: i64::from(H),
            ..tip(0)
        };
        assert!(matches!(
            push(&mut session, below, Pixels::Rgb(&frame)),
            Err(Error::OutOfRange { index: 1, .. })
        ));
        assert!(session.is_empty() && session.frame_size().is_none());

        push(&mut session, tip(0), Pixels::Rgb(&frame)).unwrap();
        let other = FrameSize::new(W, H + 1).unwrap();
        let taller = vec![0u8; (W * (H + 1) * 3) as usize];
        assert!(matches!(
            session.push(&model, other, tip(1), Pixels::Rgb(&taller)),
            Err(Error::OutOfRange { index: 1, .. })
        ));
        assert!(matches!(
            session.predict(&model, &guide, &mut goals, &mut path[1..]),
            Err(Error::LengthMismatch { .. })
        ));
        push(&mut session, tip(1), Pixels::Rgb(&rgb(1))).unwrap();
        assert_eq!(
            push(&mut session, tip(2), Pixels::Rgb(&rgb(2))),
            Err(Error::CapacityExceeded {
                what: "session frames (reset for a new clip)",
                capacity: 2,
                requested: 3,
            })
        );
        assert_eq!(session.len(), 2);
        session
            .predict(&model, &guide, &mut goals, &mut path)
            .unwrap();

        // Another model's shape is refused, by pushes and predictions.
        let strided = golden("student-causal-s3");
        assert_eq!(
            session.predict(&strided, &guide, &mut goals, &mut path),
            Err(OTHER_MODEL)
        );
        session.reset();
        assert_eq!(
            session.push(&strided, size, tip(0), Pixels::Rgb(&frame)),
            Err(OTHER_MODEL)
        );
        // Capacities: 1..=max_len.
        let max = model.architecture().max_len;
        assert!(matches!(
            Session::new(&model, 0),
            Err(Error::OutOfRange { .. })
        ));
        assert!(matches!(
            Session::new(&model, max + 1),
            Err(Error::CapacityExceeded { .. })
        ));
        assert_eq!(Session::new(&model, max).unwrap().capacity(), max);
    }

    #[test]
    fn rgba_rows_push_like_rgb_frames() {
        let model = golden("student-causal");
        let guide = Guide::Extrapolator(Extrapolator::Quadratic);
        let (mut a, mut b) = (
            Session::new(&model, 3).unwrap(),
            Session::new(&model, 3).unwrap(),
        );
        for t in 0..3 {
            let frame = rgb(t);
            let rgba: Vec<u8> = frame
                .chunks_exact(3)
                .flat_map(|p| [p[0], p[1], p[2], 255])
                .collect();
            a.push(&model, frame_size(), tip(t), Pixels::Rgb(&frame))
                .unwrap();
            b.push_rgba_rows(&model, frame_size(), tip(t), rgba.len(), |at, row| {
                row.copy_from_slice(&rgba[at..at + row.len()])
            })
            .unwrap();
        }
        let predict = |s: &mut Session| {
            let (mut goals, mut path) = ([Point::default(); 4], [Point::default(); 4]);
            s.predict(&model, &guide, &mut goals, &mut path).unwrap();
            (goals, path)
        };
        assert_eq!(predict(&mut a), predict(&mut b));
        assert!(
            b.push_rgba_rows(&model, frame_size(), tip(0), 5, |_, _| ())
                .is_err()
        );
    }
}
