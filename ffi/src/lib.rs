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

/// Build information as a NUL-terminated UTF-8 string: version, target
/// architecture and OS, profile, and the engine's model files directory
/// default ("issgeo 0.1.0 x86_64-linux release").
///
/// Ownership: the string is static (built on first call); do not free it.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_build_info() -> *const c_char {
    static INFO: std::sync::OnceLock<std::ffi::CString> = std::sync::OnceLock::new();
    INFO.get_or_init(|| {
        let profile = if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        };
        std::ffi::CString::new(format!(
            "issgeo {} {}-{} {profile}",
            env!("CARGO_PKG_VERSION"),
            std::env::consts::ARCH,
            std::env::consts::OS
        ))
        .unwrap_or_default()
    })
    .as_ptr()
}

#[cfg(test)]
mod tests {
    use super::IssgeoStatus as S;

    #[test]
    fn status_codes_are_pinned() {
        // Part of the ABI: values are never changed, only appended.
        let pinned = [
            (S::IssgeoOk, 0),
            (S::IssgeoErrNullPointer, 1),
            (S::IssgeoErrInvalidArgument, 2),
            (S::IssgeoErrUtf8, 3),
            (S::IssgeoErrBufferTooSmall, 4),
            (S::IssgeoErrIo, 5),
            (S::IssgeoErrDecode, 6),
            (S::IssgeoErrNoData, 7),
            (S::IssgeoErrLimits, 8),
            (S::IssgeoErrGdal, 9),
            (S::IssgeoErrModel, 10),
            (S::IssgeoErrCancelled, 11),
            (S::IssgeoErrPanic, 12),
        ];
        for (s, v) in pinned {
            assert_eq!(s as i32, v, "{s:?}");
        }
    }
}
