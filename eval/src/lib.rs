//! SutureFormer's evaluation, shared by the command line and the tests: the model
//! bundle folder and its runtimes ([`bundle`]), the one [`method`] type, a model's observations of a trajectory
//! ([`observations`]), the per-trajectory prediction driver of `predict` and `render`
//! ([`driver`]), the non-learned and fitted baselines ([`baseline`], [`kinematic`],
//! [`kinematic_guidance`] for the training shards), scoring prediction files ([`score`])
//! and the results table ([`evaluate`]). No command-line parsing lives here.

pub mod baseline;
pub mod bundle;
pub mod driver;
pub mod evaluate;
pub mod kinematic;
pub mod kinematic_guidance;
pub mod method;
pub mod observations;
pub mod score;
