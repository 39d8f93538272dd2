//! VIIRS-based refinement (paper §2.8): the reference subset on a frame's
//! rectified grid, histogram matching of the rectified photo to it, the
//! inputs of the optical flow on a configurable window, and the flow-based
//! correction of the GCPs that feeds the second georeferencing.
//!
//! - [`viirs`]: cut any geographic raster (a VIIRS DNB GeoTIFF in EPSG:4326,
//!   or a 2:1 plate carrée image without geotransform, taken as global) to
//!   a [`crate::warp::GeoGrid`], resample it (area average when the grid is
//!   coarser than the raster, bilinear when finer) and normalise it to
//!   [0, 255] by log + robust percentiles.
//! - [`histmatch`]: CDF matching of the photo's grey levels to the
//!   reference's over the pixels valid in both.
//! - [`prepare`]: the flow window (normalised `[x0, x1] × [y0, y1]`, pixel
//!   bounds `⌊W·x⌋`, `⌊H·y⌋`), the two flow images and where the flow can
//!   be trusted (valid pixels with local contrast).
//! - [`correct`]: move each GCP's rectified position by the flow,
//!   `x′ = x_geo + u`, `y′ = y_geo + v`, back to lon/lat through the
//!   grid's geotransform, with a flag per point, and rewrite the `.points`
//!   rows (leave-one-out residuals recomputed, columns `u,v,flag` added).
//!
//! **Sign of the flow.** The flow is computed with the matched photo as
//! the first image and the reference as the second, `prev(p) ≈ next(p +
//! f(p))`: the photo's content at rectified pixel `g` belongs at `g + f(g)`
//! in the reference, which is the paper's `x′ = x_geo + u`.
//!
//! Pixels follow the crate convention: (0, 0) is the top-left corner of the
//! top-left pixel, centres at +0.5, rows grow downwards; flow in rectified
//! pixels.

pub mod correct;
pub mod histmatch;
pub mod prepare;
pub mod viirs;

pub use correct::{CorrectionFlag, CorrectionSummary, correct_points};
pub use histmatch::{grey_of_rgba, match_histogram};
pub use prepare::{FlowInputs, FlowWindow, PixelWindow, flow_inputs};
pub use viirs::{Normalisation, ReferenceSubset, reference_subset, write_viirs_tif};
