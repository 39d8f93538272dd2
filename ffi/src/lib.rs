//! C ABI of issgeo: `libissgeo.so` / `libissgeo.a`, header `include/issgeo.h`
//! (generated from this crate by cbindgen, see `tools/gen-header`).
//!
//! Rules every function follows (tested from C in `tests/c_abi.rs`):
//! - returns an `int32_t` status ([`IssgeoStatus`]: 0 = OK; codes are
//!   numbered explicitly and only ever appended);
//! - on failure, a message naming the problem (and the file) is kept per
//!   thread and read with [`issgeo_last_error_message`];
//! - out-parameters are written only on success;
//! - no panic crosses the boundary: every body runs under `catch_unwind`
//!   and a panic becomes `ISSGEO_ERR_PANIC`;
//! - objects are opaque handles created by `issgeo_<object>_new`/`_load`
//!   and released by `issgeo_<object>_free`, which accepts NULL;
//! - units at this edge: degrees for latitude/longitude and angles, metres,
//!   seconds, millimetres for focal lengths and sensors (as EXIF), UNIX time
//!   in seconds (UTC) for instants.
#![allow(clippy::missing_safety_doc)]
#![warn(clippy::undocumented_unsafe_blocks)]

mod camera;
mod georef;
mod orbit;
mod pipeline;
mod render;
mod status;
mod tps;

pub use camera::*;
pub use georef::*;
pub use orbit::*;
pub use pipeline::*;
pub use render::*;
pub use status::*;
pub use tps::*;

use std::ffi::c_char;

/// The library version as a NUL-terminated UTF-8 string ("0.1.0").
///
/// Ownership: the string is static; the caller must not free it.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}
