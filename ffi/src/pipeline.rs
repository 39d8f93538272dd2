//! The whole pipeline on an experiment folder, with a progress callback of
//! GDAL's `GDALProgressFunc` shape (return 0 to cancel).

use std::ffi::{CString, c_char, c_int, c_void};

use crate::status::{c_path, guard};

/// A progress callback with the signature of GDAL's `GDALProgressFunc`:
/// `complete` in [0, 1], a short message (valid during the call only), the
/// caller's `arg`; return non-zero to go on, 0 to cancel.
pub type IssgeoProgressFunc =
    Option<unsafe extern "C" fn(complete: f64, message: *const c_char, arg: *mut c_void) -> c_int>;

/// Frame counts after a run.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IssgeoRunSummary {
    pub frames: u32,
    pub ok: u32,
    pub low_confidence: u32,
    pub rejected: u32,
    pub missing: u32,
}

/// Run every stage (orient, simulate, match, georef) of the experiment at
/// `experiment` (its `exp.toml` or the folder holding it), writing the
/// experiment folder's files; frames already done are skipped unless
/// `force` is non-zero. `progress` (may be NULL) is called with the fraction
/// done; when it returns 0 the run stops with `ISSGEO_ERR_CANCELLED`, and
/// every file written so far is complete (outputs are atomic; `status.json`
/// records the frames done). `*summary` (may be NULL) is written on success.
/// Per-frame failures are not errors: they are counted in `rejected` and
/// explained in `status.json`.
///
/// # Safety
/// `experiment` is a C string; `progress` and `arg` as for GDAL;
/// `summary` NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_pipeline_run(
    experiment: *const c_char,
    force: i32,
    progress: IssgeoProgressFunc,
    arg: *mut c_void,
    summary: *mut IssgeoRunSummary,
) -> i32 {
    guard(|| {
        // SAFETY: NULL or a C string (checked).
        let path = unsafe { c_path(experiment, "experiment") }?;
        let mut cb = |fraction: f64, msg: &str| -> bool {
            match progress {
                None => true,
                Some(f) => {
                    let m = CString::new(msg.replace('\0', " ")).unwrap_or_default();
                    // SAFETY: the caller's callback, called as GDAL would.
                    unsafe { f(fraction, m.as_ptr(), arg) != 0 }
                }
            }
        };
        let s = engine::pipeline::run::run(&path, force != 0, &mut cb)?;
        if !summary.is_null() {
            let c = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
            // SAFETY: non-NULL and writable by contract.
            unsafe {
                *summary = IssgeoRunSummary {
                    frames: c(s.frames),
                    ok: c(s.ok),
                    low_confidence: c(s.low_confidence),
                    rejected: c(s.rejected),
                    missing: c(s.missing),
                };
            }
        }
        Ok(())
    })
}
