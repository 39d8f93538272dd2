//! Synthetic photographs with known truth, for testing and evaluating the
//! pipeline end to end.
//!
//! - [`exif_writer`]: a minimal EXIF block (Make, Model, capture time to the
//!   millisecond, focal length, pixel size) so that a synthetic JPEG reads
//!   like a camera's through [`crate::camera::read_photo_info`].
//! - [`truth`]: a timelapse rendered from a real ephemeris at known
//!   pointings (optionally drifting), with lens distortion, a camera-clock
//!   error and photographic degradations, written as `raw/<ID>.JPG` plus
//!   `truth.json` holding every frame's true camera.
//! - [`hard`]: random scenes over the whole pointing range, rendered from a
//!   finer texture than the pipeline's reference with clouds, limb,
//!   airglow, stars, lightning, ISS structure and a Brown lens, each an
//!   experiment with only a mission and a TLE file (`issgeo synth --scenes`).

pub mod exif_writer;
pub mod hard;
pub mod truth;

pub use exif_writer::{ExifFields, encode_jpeg_with_exif, exif_app1, round_to_ms};
pub use truth::{
    Degradation, FrameTruth, TimelapseSpec, Truth, degrade, exact_gcps, exact_gcps_grid, generate,
    load_truth,
};
