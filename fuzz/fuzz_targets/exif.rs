//! Arbitrary bytes as a photo file → JPEG checks → EXIF → camera intrinsics.
//!
//! Covers `camera::exif::read_photo_info_from_bytes`: the marker walk
//! (`check_jpeg_structure`), the full decode of `verify_jpeg` (under the
//! photo decode limit), the frame-header size, the EXIF reader
//! (kamadak-exif) and our parsing of DateTimeOriginal / SubSecTimeOriginal /
//! OffsetTimeOriginal / FocalLength; then `sensor::intrinsics_for_photo`
//! on what was read.
#![no_main]

use std::path::Path;

use issgeo::camera::{intrinsics_for_photo, read_photo_info_from_bytes};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let name = Path::new("ISS000-E-1.JPG");
    if let Ok(info) = read_photo_info_from_bytes(data, name) {
        let _ = intrinsics_for_photo(&info, None);
        let _ = intrinsics_for_photo(&info, Some((35.9, 23.9)));
    }
});
