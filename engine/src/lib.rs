//! issgeo: georeferencing of nighttime photographs taken from the
//! International Space Station, on the CPU.
//!
//! Conventions used throughout the crate (see ARCHITECTURE.md):
//! - SI units and radians inside; degrees and kilometres only at the edges
//!   (CLI, configuration, files), with the unit in the name (`alt_km`).
//! - The frame of every vector is in its name or type: `_ecef`, `_teme`,
//!   [`earth::Geodetic`].
//! - Pixels: (0, 0) is the top-left corner of the top-left pixel, pixel
//!   centres are at +0.5, rows grow downwards.
//! - Times are UTC (`chrono::DateTime<Utc>`); UT1 = UTC is assumed.
#![deny(unsafe_code)]

pub mod camera;
pub mod download;
pub mod earth;
pub mod error;
pub mod eval;
pub mod export;
pub mod flow;
pub mod gcp;
pub mod georef;
pub mod io;
pub mod limits;
pub mod matcher;
pub mod orbit;
pub mod orientation;
pub mod pipeline;
pub mod raycast;
pub mod refine;
pub mod render;
pub mod report;
pub mod simulate;
#[doc(hidden)]
pub mod testing;
pub mod texture;
pub mod warp;

pub use error::{Error, Result};
pub use limits::Limits;

/// The library version (from Cargo.toml).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
