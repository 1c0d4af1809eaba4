//! Procedural suturing scenes through an endoscope, deterministic to the byte.
//!
//! A [`Generator`] (a [`SceneConfig`] distribution plus a seed) draws a
//! [`PatientStyle`] per patient (tissue palette, needle, handedness, surgeon speed style)
//! and a [`Clip`] per trajectory: one stitch of a running suture. A clip renders any
//! frame, or any crop window of it, on demand, with identical bytes on every target:
//! integer hashes for randomness, `libm` for transcendental functions, plain IEEE
//! arithmetic in a fixed order (no fused multiply-add), no hash-map iteration.
//!
//! The scene carries the visual causes of the needle's motion: the curved needle turns
//! about its own centre during the bite, so its tip follows the needle's projected
//! circle, disappears under the tissue between the entry and exit points on the two
//! sides of the wound, and comes out into the open jaws of a grasper (the surgeon's other
//! hand), which pulls the needle out along its own axis. The grasper's axis is drawn per
//! clip independently of everything the tip did before, and the grasper is in view next
//! to the tip from the first frame (it steadies the tissue beside the entry point, then
//! moves over the wound to wait at the exit point): where the needle goes after the exit
//! is shown by the scene, not by the path so far.
//!
//! Each clip also carries nine expert-style keyframes ([`Clip::keyframes`]) at the phase
//! events, clicked on integer pixels; the true rendered tip per frame ([`Clip::tip`]) and
//! its visibility ([`Clip::tip_visible`]); and the visible scene parameters that shape its
//! future ([`Clip::scene_parameters`], named by [`SCENE_PARAMETERS`]).
//!
//! ```
//! use sutureformer_synth::{Generator, SceneConfig};
//! let cfg = SceneConfig { width: 320, height: 240, ..SceneConfig::default() };
//! let generator = Generator::new(cfg, 7).unwrap();
//! let clip = generator.clip(0, 0);
//! let mut frame = vec![0u8; 320 * 240 * 3];
//! clip.render(0, &mut frame).unwrap();
//! let keyframes = clip.keyframes();
//! assert_eq!(keyframes[8].frame, clip.n_frames() - 1);
//! ```
#![no_std]
extern crate alloc;

mod camera;
mod clip;
mod config;
mod error;
mod generator;
mod grasper;
mod math;
mod motion;
mod params;
mod patient;
mod raster;
mod rng;
mod scene;
mod texture;

pub use clip::{Clip, Event, Keyframe, Phase};
pub use config::{ArcChoice, CountInterval, Interval, SceneConfig};
pub use error::Error;
pub use generator::Generator;
pub use params::SCENE_PARAMETERS;
pub use patient::{Handedness, NeedleArc, PatientStyle};

/// The generator's version, recorded in datasets: the same version, configuration and seed
/// render the same bytes.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
