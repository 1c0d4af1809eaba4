//! Drawing: paths and labels on frames ([`overlay`]), and the figures `predict` and
//! `render` write — the overlay image, the clip GIF, contact sheets ([`figure`]).

pub mod figure;
pub mod overlay;
