//! Orientation search (paper §2.3): image similarity between a real photo
//! and a synthetic render, and the search over camera pointing that uses it.
//!
//! - [`ssim`]: the structural similarity index of Wang et al. (2004) with
//!   the Gaussian window, native and multi-threaded, numerically matching
//!   scikit-image's `structural_similarity(gaussian_weights=True, sigma=1.5,
//!   use_sample_covariance=False)`.
pub mod blind;
pub mod refine;
pub mod search;
pub mod ssim;
