//! The JS API (wasm-bindgen). Types are converted here and nothing else happens: every
//! method delegates to the plain-Rust modules, and every error becomes a JS `Error`
//! whose message is the crate [`Error`]'s.
//!
//! Points cross the boundary as interleaved `Float64Array`s `[x0, y0, x1, y1, ...]` in
//! pixels (x right, y down).

use sutureformer_bundle::{Bundle, FILES, KINEMATIC_FILE};
use sutureformer_core::annotate::Keyframe;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::split::{self, Setting};
use wasm_bindgen::Clamped;
use wasm_bindgen::prelude::*;
use web_sys::{CanvasRenderingContext2d, ImageData};

use crate::analysis::{self, interleave, points};
use crate::draw;
use crate::error::During;
use crate::{Error, clip, embedded, labels, predictor};

fn frame_size(width: u32, height: u32) -> Result<FrameSize, Error> {
    FrameSize::new(width, height).during("frame size")
}

fn setting(name: &str) -> Result<Setting, Error> {
    name.parse().during("setting")
}

/// Whether this build has WebAssembly SIMD128 on (it should: see `.cargo/config.toml`).
#[wasm_bindgen]
pub fn simd128() -> bool {
    cfg!(target_feature = "simd128")
}

/// The crate version.
#[wasm_bindgen]
pub fn version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// The repository folder of the embedded bundle.
#[wasm_bindgen(js_name = embeddedBundleDir)]
pub fn embedded_bundle_dir() -> String {
    embedded::EMBEDDED_DIR.to_string()
}

/// The integer tip pixel `[x, y]` a clicked or labelled point `(x, y)` of a
/// `width × height` frame becomes (rounded half away from zero, clamped into the frame):
/// the crop centre `pushRgba` uses.
#[wasm_bindgen(js_name = tipPixel)]
pub fn tip_pixel(width: u32, height: u32, x: f64, y: f64) -> Result<Vec<i32>, JsError> {
    let (px, py) = predictor::tip_pixel(frame_size(width, height)?, x, y)?;
    // Inside a frame of at most u32::MAX... pixels; frames this API sees fit i32.
    let fit = |v: i64| {
        i32::try_from(v).map_err(|_| Error::argument("tip pixel", format!("{v} does not fit i32")))
    };
    Ok(vec![fit(px)?, fit(py)?])
}

/// A model taking one video frame at a time.
#[wasm_bindgen]
pub struct Predictor(predictor::Predictor);

#[wasm_bindgen]
impl Predictor {
    /// The student compiled into the module, verified like any bundle.
    pub fn embedded() -> Result<Predictor, JsError> {
        Ok(Predictor(predictor::Predictor::new(
            embedded::bundle()?,
            None,
        )?))
    }

    /// A predictor from a bundle's files (`model.json`, `weights.safetensors`,
    /// `encoder.onnx`, `policy.onnx`, and for a kinematic-guided bundle (format version
    /// 2) `kinematic.safetensors`; omit it otherwise), verified as the CLI verifies a
    /// bundle folder: format version, every listed file's size and SHA-256, the weights
    /// and the kinematic predictor.
    #[wasm_bindgen(js_name = fromBundle)]
    pub fn from_bundle(
        manifest: &[u8],
        weights: &[u8],
        encoder: &[u8],
        policy: &[u8],
        kinematic: Option<Vec<u8>>,
    ) -> Result<Predictor, JsError> {
        let files = [weights, encoder, policy];
        let bundle = Bundle::verify(manifest, |name| {
            if name == KINEMATIC_FILE {
                return kinematic.clone();
            }
            FILES
                .iter()
                .position(|&f| f == name)
                .map(|i| files[i].to_vec())
        })
        .map_err(Error::from)?;
        Ok(Predictor(predictor::Predictor::new(bundle, None)?))
    }

    /// The model's name (from its manifest).
    #[wasm_bindgen(getter)]
    pub fn name(&self) -> String {
        self.0.bundle().manifest().name.clone()
    }

    /// `causal` (streams) or `window`.
    #[wasm_bindgen(getter, js_name = guidanceMode)]
    pub fn guidance_mode(&self) -> String {
        self.0.model().guidance().name().to_string()
    }

    /// The setting it was trained for, `kf6` or `kf3`.
    #[wasm_bindgen(getter)]
    pub fn setting(&self) -> String {
        self.0.bundle().setting().name().to_string()
    }

    /// The test-time extrapolator of its manifest.
    #[wasm_bindgen(getter)]
    pub fn extrapolator(&self) -> String {
        self.0.extrapolator().to_string()
    }

    /// Crop size `S`.
    #[wasm_bindgen(getter, js_name = cropSize)]
    pub fn crop_size(&self) -> usize {
        self.0.model().crop()
    }

    /// Observation stride.
    #[wasm_bindgen(getter, js_name = obsStride)]
    pub fn obs_stride(&self) -> usize {
        self.0.model().obs_stride()
    }

    /// Frames pushed since the last reset.
    #[wasm_bindgen(getter)]
    pub fn length(&self) -> usize {
        self.0.len()
    }

    /// The most frames a clip may push.
    #[wasm_bindgen(getter)]
    pub fn capacity(&self) -> usize {
        self.0.capacity()
    }

    /// Forgets every frame (a new clip follows).
    pub fn reset(&mut self) -> Result<(), JsError> {
        Ok(self.0.reset()?)
    }

    /// Pushes the next frame with its needle tip at pixel `(x, y)` and annotation
    /// `confidence` in `[0, 1]` (1 on a keyframe).
    #[wasm_bindgen(js_name = pushImageData)]
    pub fn push_image_data(
        &mut self,
        image: &ImageData,
        x: f64,
        y: f64,
        confidence: f64,
    ) -> Result<(), JsError> {
        // `ImageData::data()` would copy the whole frame into wasm; read its array instead.
        let data: js_sys::Uint8ClampedArray = js_sys::Reflect::get(image, &"data".into())
            .map_err(|_| Error::argument("ImageData", "no data array".to_string()))?
            .unchecked_into();
        let bytes = js_sys::Uint8Array::new_with_byte_offset_and_length(
            &data.buffer(),
            data.byte_offset(),
            data.length(),
        );
        self.push_rgba(&bytes, image.width(), image.height(), x, y, confidence)
    }

    /// [`push_image_data`](Self::push_image_data) from RGBA bytes (`width × height × 4`,
    /// a `Uint8Array` or `Uint8ClampedArray`). Only the crop window's rows are copied into
    /// wasm memory, not the whole frame.
    #[wasm_bindgen(js_name = pushRgba)]
    pub fn push_rgba(
        &mut self,
        rgba: &js_sys::Uint8Array,
        width: u32,
        height: u32,
        x: f64,
        y: f64,
        confidence: f64,
    ) -> Result<(), JsError> {
        let len = rgba.length() as usize;
        Ok(self
            .0
            .push_rgba_rows(len, width, height, x, y, confidence, |at, row| {
                rgba.subarray(at as u32, (at + row.len()) as u32)
                    .copy_to(row);
            })?)
    }

    /// Pushes the next frame from its `S×S` RGB window (HWC, `S = cropSize`) centred on
    /// integer tip pixel `(x, y)` of a `width × height` frame (what `pushRgba` cuts out
    /// of a full frame; `SynthClip.renderWindow` renders exactly that).
    #[wasm_bindgen(js_name = pushWindow)]
    pub fn push_window(
        &mut self,
        window: &[u8],
        width: u32,
        height: u32,
        x: i32,
        y: i32,
        confidence: f64,
    ) -> Result<(), JsError> {
        Ok(self
            .0
            .push_window(window, width, height, x.into(), y.into(), confidence)?)
    }

    /// [`push_window`](Self::push_window) from an `S×S` RGBA window, e.g.
    /// `ctx.getImageData(x - S/2, y - S/2, S, S)` of the frame on a canvas (pixels
    /// outside the canvas come back transparent black, as a crop's are 0), with `(x, y)`
    /// from [`tip_pixel`]. Cheaper than `pushImageData`: only the window crosses into wasm.
    #[wasm_bindgen(js_name = pushRgbaWindow)]
    pub fn push_rgba_window(
        &mut self,
        window: &[u8],
        width: u32,
        height: u32,
        x: i32,
        y: i32,
        confidence: f64,
    ) -> Result<(), JsError> {
        Ok(self
            .0
            .push_rgba_window(window, width, height, x.into(), y.into(), confidence)?)
    }

    /// Predicts the tip over the next `n` frames.
    pub fn predict(&mut self, n: usize) -> Result<Prediction, JsError> {
        let p = self.0.predict(n)?;
        Ok(Prediction {
            positions: interleave(&p.positions),
            goals: interleave(&p.goals),
        })
    }

    /// The observed (integer) tip pixels pushed so far.
    pub fn observed(&self) -> Vec<f64> {
        self.0.observed().flat_map(|p| [p.x, p.y]).collect()
    }
}

/// A prediction, in pixels.
#[wasm_bindgen]
pub struct Prediction {
    positions: Vec<f64>,
    goals: Vec<f64>,
}

#[wasm_bindgen]
impl Prediction {
    /// The predicted path, one point per future frame.
    #[wasm_bindgen(getter)]
    pub fn positions(&self) -> Vec<f64> {
        self.positions.clone()
    }

    /// The extrapolator's goals the policy was guided by (the baseline path).
    #[wasm_bindgen(getter)]
    pub fn goals(&self) -> Vec<f64> {
        self.goals.clone()
    }
}

/// Per-frame labels: from [`densify`], [`parse_labels`] or a clip.
#[wasm_bindgen]
pub struct Labels {
    frames: Vec<u32>,
    xy: Vec<f64>,
    confidence: Vec<f64>,
    keyframe: Vec<u8>,
}

#[wasm_bindgen]
impl Labels {
    /// Video frame number of each label.
    #[wasm_bindgen(getter)]
    pub fn frames(&self) -> Vec<u32> {
        self.frames.clone()
    }

    /// Tip pixels, interleaved.
    #[wasm_bindgen(getter)]
    pub fn xy(&self) -> Vec<f64> {
        self.xy.clone()
    }

    /// Confidence of each label.
    #[wasm_bindgen(getter)]
    pub fn confidence(&self) -> Vec<f64> {
        self.confidence.clone()
    }

    /// 1 where the label is a keyframe, else 0.
    #[wasm_bindgen(getter, js_name = isKeyframe)]
    pub fn is_keyframe(&self) -> Vec<u8> {
        self.keyframe.clone()
    }

    /// Number of labels.
    #[wasm_bindgen(getter)]
    pub fn length(&self) -> usize {
        self.frames.len()
    }
}

impl From<Vec<sutureformer_core::annotate::Label>> for Labels {
    fn from(l: Vec<sutureformer_core::annotate::Label>) -> Self {
        Labels {
            frames: l.iter().map(|l| l.frame_index).collect(),
            xy: l.iter().flat_map(|l| [l.x as f64, l.y as f64]).collect(),
            confidence: l.iter().map(|l| l.confidence).collect(),
            keyframe: l.iter().map(|l| u8::from(l.is_keyframe)).collect(),
        }
    }
}

/// Densifies clicked keyframes (`frames[i]` strictly increasing, at `xy[2i], xy[2i+1]`)
/// into one label per frame with core's natural cubic spline.
#[wasm_bindgen]
pub fn densify(frames: &[u32], xy: &[f64], width: u32, height: u32) -> Result<Labels, JsError> {
    let pts = points(xy)?;
    if pts.len() != frames.len() {
        return Err(Error::argument(
            "keyframes",
            format!("{} frames but {} points", frames.len(), pts.len()),
        )
        .into());
    }
    let keyframes: Vec<Keyframe> = frames
        .iter()
        .zip(&pts)
        .map(|(&frame_index, p)| Keyframe {
            frame_index,
            x: p.x,
            y: p.y,
        })
        .collect();
    Ok(analysis::densify(&keyframes, frame_size(width, height)?)?.into())
}

/// Observed frames under `setting` (`kf6`/`kf3`) of a trajectory with these per-frame
/// keyframe flags (1 = keyframe): frames `0..n` are observed, the rest predicted (core's
/// kfK split, method.md §2).
#[wasm_bindgen(js_name = observedFrames)]
pub fn observed_frames(is_keyframe: &[u8], setting_name: &str) -> Result<usize, JsError> {
    let s = setting(setting_name)?;
    let split = split::split(is_keyframe.iter().map(|&k| k != 0), s)
        .map_err(|skip| Error::argument("setting", format!("{s}: {skip}")))?;
    Ok(split.n_obs)
}

/// Parses a labels file in the reference format for a `width × height` clip.
#[wasm_bindgen(js_name = parseLabels)]
pub fn parse_labels(text: &[u8], width: u32, height: u32) -> Result<Labels, JsError> {
    let l = labels::parse(text, frame_size(width, height)?)?;
    Ok(Labels {
        frames: l.entries.iter().map(|e| e.frame_index).collect(),
        xy: l
            .entries
            .iter()
            .flat_map(|e| [e.x as f64, e.y as f64])
            .collect(),
        confidence: l.entries.iter().map(|e| e.confidence).collect(),
        keyframe: l.entries.iter().map(|e| u8::from(e.is_keyframe)).collect(),
    })
}

/// Continues the observed path `n` frames with extrapolator `method` (`hold`,
/// `constant-velocity`, `quadratic`, `circle`).
#[wasm_bindgen]
pub fn extrapolate(
    method: &str,
    observed: &[f64],
    width: u32,
    height: u32,
    n: usize,
) -> Result<Vec<f64>, JsError> {
    let method = method.parse().during("extrapolator")?;
    let out = analysis::extrapolate(method, &points(observed)?, frame_size(width, height)?, n)?;
    Ok(interleave(&out))
}

/// ADE, FDE and discrete Fréchet distance of a path against the truth, in pixels.
#[wasm_bindgen]
pub struct Scores {
    /// Mean distance.
    pub ade: f64,
    /// Final distance.
    pub fde: f64,
    /// Discrete Fréchet distance.
    pub frechet: f64,
}

/// Scores predicted points against true points (same length) over every frame.
#[wasm_bindgen]
pub fn score(pred: &[f64], truth: &[f64]) -> Result<Scores, JsError> {
    let s = analysis::score(&points(pred)?, &points(truth)?)?;
    Ok(Scores {
        ade: s.ade,
        fde: s.fde,
        frechet: s.frechet,
    })
}

/// Draws a path (`observed`, `truth`, `prediction` or `baseline`) in the paper's colour.
#[wasm_bindgen(js_name = drawPath)]
pub fn draw_path(
    ctx: &CanvasRenderingContext2d,
    xy: &[f64],
    kind: &str,
    line_width: f64,
) -> Result<(), JsError> {
    Ok(draw::path(ctx, xy, draw::parse_kind(kind)?, line_width)?)
}

/// The CSS colour of a path kind.
#[wasm_bindgen(js_name = pathColour)]
pub fn path_colour(kind: &str) -> Result<String, JsError> {
    Ok(draw::css(draw::parse_kind(kind)?))
}

/// The embedded synthetic clip, rendered frame by frame.
#[wasm_bindgen]
pub struct SynthClip(clip::SynthClip);

#[wasm_bindgen]
impl SynthClip {
    /// The embedded clip (fixed seed, default scene distribution).
    pub fn embedded() -> Result<SynthClip, JsError> {
        Ok(SynthClip(clip::SynthClip::embedded()?))
    }

    /// Frame width.
    #[wasm_bindgen(getter)]
    pub fn width(&self) -> u32 {
        self.0.frame_size().width()
    }

    /// Frame height.
    #[wasm_bindgen(getter)]
    pub fn height(&self) -> u32 {
        self.0.frame_size().height()
    }

    /// Number of frames.
    #[wasm_bindgen(getter, js_name = nFrames)]
    pub fn n_frames(&self) -> u32 {
        self.0.n_frames()
    }

    /// Frames per second.
    #[wasm_bindgen(getter)]
    pub fn fps(&self) -> f64 {
        self.0.fps()
    }

    /// Its labels (the nine keyframes densified).
    pub fn labels(&self) -> Labels {
        self.0.labels().to_vec().into()
    }

    /// The rendered tip of every frame, interleaved.
    pub fn truth(&self) -> Vec<f64> {
        interleave(&self.0.truth())
    }

    /// Frame `frame` as RGBA bytes.
    #[wasm_bindgen(js_name = renderRgba)]
    pub fn render_rgba(&mut self, frame: u32) -> Result<Vec<u8>, JsError> {
        let f = self.0.frame_size();
        let mut out = vec![0u8; f.width() as usize * f.height() as usize * 4];
        self.0.render_rgba(frame, &mut out)?;
        Ok(out)
    }

    /// The `crop × crop` RGB window (HWC) of frame `frame` centred on pixel `(x, y)`,
    /// rendering only the window (for `Predictor.pushWindow`).
    #[wasm_bindgen(js_name = renderWindow)]
    pub fn render_window(&self, frame: u32, x: i32, y: i32, crop: u32) -> Result<Vec<u8>, JsError> {
        let mut out = vec![0u8; crop as usize * crop as usize * 3];
        self.0
            .render_window(frame, x.into(), y.into(), crop, &mut out)?;
        Ok(out)
    }

    /// Frame `frame` as `ImageData`.
    #[wasm_bindgen(js_name = renderImageData)]
    pub fn render_image_data(&mut self, frame: u32) -> Result<ImageData, JsError> {
        let f = self.0.frame_size();
        let rgba = self.render_rgba(frame)?;
        ImageData::new_with_u8_clamped_array_and_sh(Clamped(&rgba), f.width(), f.height())
            .map_err(|_| JsError::new("ImageData could not be created"))
    }
}
