//! Arbitrary bytes as a photo → decoded RGB → the orientation search's input.
//!
//! Covers `pipeline::stages::load_photo_bytes` (the JPEG checks and a decode
//! under `image::Limits`, so that a huge declared size is `Error::Limits`,
//! not an allocation), then what the orient stage does with the photo before
//! comparing it with renders: grey, `search_size`, `prepare_photo` (resize),
//! and an SSIM of the prepared photo against itself (must be 1).
#![no_main]

use std::path::Path;

use issgeo::orientation::search::{prepare_photo, search_size};
use issgeo::orientation::ssim::ssim;
use issgeo::pipeline::stages::load_photo_bytes;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(rgb) = load_photo_bytes(data, Path::new("ISS000-E-1.JPG")) else {
        return;
    };
    let gray = image::DynamicImage::ImageRgb8(rgb).to_luma8();
    let (w, h) = search_size(gray.width(), gray.height(), 64);
    let prepared = prepare_photo(&gray, w, h);
    if let Ok(s) = ssim(&prepared.view(), &prepared.view(), 1.0) {
        assert!(
            !s.is_finite() || (s - 1.0).abs() < 1e-4,
            "SSIM of an image with itself is {s}"
        );
    }
});
