//! The classical methods a user would otherwise use, producing the same map A → B as the
//! network: nearest neighbour after normalisation, and non-rigid CPD.
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::Axis;
use tm_geom::spatial::PointIndex;
use tm_geom::{GeomError, Point};

use crate::cpd::{cpd_nonrigid, CpdOptions};

/// A map A → B and A's registration onto B (in B's frame).
pub struct BaselineResult {
    /// Row i: index in B.
    pub a_to_b: Vec<usize>,
    /// A moved onto B (for NN: A in B's normalised frame mapped back).
    pub registered: Vec<Point>,
}

/// Both shapes in a common frame: each centred at its area-weighted mean, B's height scale.
fn common_frame(a: &[Point], b: &[Point], up: Axis) -> Result<(Vec<Point>, Frame, Vec<Point>), GeomError> {
    let fb = Frame::fit(b, up, ScaleMode::Height(MODEL_HEIGHT))?;
    let fa = Frame::fit(a, up, ScaleMode::Fixed(fb.scale))?;
    Ok((fa.to_model(a), fb, fb.to_model(b)))
}

/// Nearest neighbour after normalisation.
///
/// # Errors
/// Degenerate input (empty, non-finite, zero height).
pub fn nearest_neighbour(a: &[Point], b: &[Point], up: Axis) -> Result<BaselineResult, GeomError> {
    let (am, fb, bm) = common_frame(a, b, up)?;
    let a_to_b = PointIndex::new(&bm).nearest_map(&am);
    Ok(BaselineResult { a_to_b, registered: fb.from_model(&am) })
}

/// Non-rigid CPD of A onto B after normalisation, then nearest neighbour.
///
/// # Errors
/// Degenerate input.
pub fn cpd(a: &[Point], b: &[Point], up: Axis, opts: &CpdOptions) -> Result<BaselineResult, GeomError> {
    let (am, fb, bm) = common_frame(a, b, up)?;
    let moved = cpd_nonrigid(&bm, &am, opts).moved;
    let a_to_b = PointIndex::new(&bm).nearest_map(&moved);
    Ok(BaselineResult { a_to_b, registered: fb.from_model(&moved) })
}
