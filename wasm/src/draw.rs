//! Paths on a canvas in the paper's colours (the CLI's overlays use the same ones):
//! observed yellow, ground truth green, prediction red, a baseline blue.

use web_sys::CanvasRenderingContext2d;

use crate::Error;

pub use sutureformer_assets::PathKind;

/// The kind named `observed`, `truth`, `prediction` or `baseline`.
pub fn parse_kind(name: &str) -> Result<PathKind, Error> {
    PathKind::from_name(name).ok_or_else(|| {
        Error::argument(
            "path kind",
            format!("{name:?} (observed, truth, prediction or baseline)"),
        )
    })
}

/// A kind's colour (the palette of `sutureformer-assets`, the CLI's overlay colours) as
/// CSS.
pub fn css(kind: PathKind) -> String {
    let [r, g, b] = kind.rgb();
    format!("rgb({r}, {g}, {b})")
}

/// Draws the polyline through interleaved pixel points `xy` (`[x0, y0, x1, y1, ...]`)
/// in `kind`'s colour, `width` pixels wide, with a dot at its end (and at a lone point).
/// Non-finite points are refused.
pub fn path(
    ctx: &CanvasRenderingContext2d,
    xy: &[f64],
    kind: PathKind,
    width: f64,
) -> Result<(), Error> {
    let pts = crate::analysis::points(xy)?;
    if let Some(i) = pts.iter().position(|p| !p.is_finite()) {
        return Err(Error::argument("path", format!("point {i} is not finite")));
    }
    if !(width.is_finite() && width > 0.0) {
        return Err(Error::argument("line width", format!("{width} (positive)")));
    }
    let Some(last) = pts.last() else {
        return Ok(());
    };
    let css = css(kind);
    ctx.save();
    ctx.set_stroke_style_str(&css);
    ctx.set_fill_style_str(&css);
    ctx.set_line_width(width);
    ctx.set_line_join("round");
    ctx.set_line_cap("round");
    if kind == PathKind::Baseline {
        // A dashed line keeps the baseline apart from the prediction where they overlap.
        let dash = js_sys::Array::of2(&(2.5 * width).into(), &(1.5 * width).into());
        // Cannot fail for an array of finite numbers.
        let _ = ctx.set_line_dash(&dash);
    }
    ctx.begin_path();
    ctx.move_to(pts[0].x, pts[0].y);
    for p in &pts[1..] {
        ctx.line_to(p.x, p.y);
    }
    ctx.stroke();
    ctx.begin_path();
    ctx.arc(last.x, last.y, 1.5 * width, 0.0, core::f64::consts::TAU)
        .map_err(|_| Error::argument("path", "the end dot could not be drawn"))?;
    ctx.fill();
    ctx.restore();
    Ok(())
}
