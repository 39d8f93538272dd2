//! C ABI of issgeo (`libissgeo.so` / `libissgeo.a`, header `include/issgeo.h`).
//!
//! This crate grows with the engine; for now it exports the version.

use std::ffi::c_char;

/// The library version as a NUL-terminated UTF-8 string ("0.1.0").
///
/// Ownership: the string is static; the caller must not free it.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}
