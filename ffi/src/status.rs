//! Status codes, the thread-local last error, the panic guard and the
//! library's thread pool.

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, Once};

/// Status returned by every function. Values are fixed forever; new codes are
/// only appended.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IssgeoStatus {
    /// Success.
    IssgeoOk = 0,
    /// A required pointer argument was NULL.
    IssgeoErrNullPointer = 1,
    /// An argument is out of its allowed range.
    IssgeoErrInvalidArgument = 2,
    /// A string argument is not valid UTF-8.
    IssgeoErrUtf8 = 3,
    /// A caller buffer is too small for the result.
    IssgeoErrBufferTooSmall = 4,
    /// The operating system refused a read or a write.
    IssgeoErrIo = 5,
    /// A file is not what it claims to be (truncated JPEG, bad TLE, …).
    IssgeoErrDecode = 6,
    /// The data cannot answer the request (no TLE near the time, …).
    IssgeoErrNoData = 7,
    /// The request exceeds a configured limit.
    IssgeoErrLimits = 8,
    /// GDAL reported an error.
    IssgeoErrGdal = 9,
    /// A model file could not be loaded or run.
    IssgeoErrModel = 10,
    /// The operation was cancelled by the progress callback.
    IssgeoErrCancelled = 11,
    /// An internal error (a bug): the library caught a panic.
    IssgeoErrPanic = 12,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

pub(crate) fn set_last_error(msg: &str) {
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// The message of the last failed call on this thread ("" if none).
///
/// Ownership: the string belongs to the library and stays valid until the
/// next issgeo call on the same thread; copy it to keep it.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_last_error_message() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// A static English name of a status code ("ISSGEO_OK", …; "unknown status"
/// for a value that is not a code). Ownership: static; do not free.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_status_string(status: i32) -> *const c_char {
    let s: &'static [u8] = match status {
        0 => b"ISSGEO_OK\0",
        1 => b"ISSGEO_ERR_NULL_POINTER\0",
        2 => b"ISSGEO_ERR_INVALID_ARGUMENT\0",
        3 => b"ISSGEO_ERR_UTF8\0",
        4 => b"ISSGEO_ERR_BUFFER_TOO_SMALL\0",
        5 => b"ISSGEO_ERR_IO\0",
        6 => b"ISSGEO_ERR_DECODE\0",
        7 => b"ISSGEO_ERR_NO_DATA\0",
        8 => b"ISSGEO_ERR_LIMITS\0",
        9 => b"ISSGEO_ERR_GDAL\0",
        10 => b"ISSGEO_ERR_MODEL\0",
        11 => b"ISSGEO_ERR_CANCELLED\0",
        12 => b"ISSGEO_ERR_PANIC\0",
        _ => b"unknown status\0",
    };
    s.as_ptr().cast()
}

/// An error on the way out of a function: status + message.
pub(crate) struct Failure(pub IssgeoStatus, pub String);

impl From<engine::Error> for Failure {
    fn from(e: engine::Error) -> Self {
        use engine::Error as E;
        let code = match &e {
            E::Io { .. } => IssgeoStatus::IssgeoErrIo,
            E::Decode { .. } => IssgeoStatus::IssgeoErrDecode,
            E::Parameter { .. } => IssgeoStatus::IssgeoErrInvalidArgument,
            E::Limits { .. } => IssgeoStatus::IssgeoErrLimits,
            E::NoData { .. } => IssgeoStatus::IssgeoErrNoData,
            E::Gdal { .. } => IssgeoStatus::IssgeoErrGdal,
            E::Model { .. } => IssgeoStatus::IssgeoErrModel,
            E::Cancelled { .. } => IssgeoStatus::IssgeoErrCancelled,
            _ => IssgeoStatus::IssgeoErrInvalidArgument,
        };
        Failure(code, e.to_string())
    }
}

pub(crate) type FfiResult<T = ()> = Result<T, Failure>;

pub(crate) fn invalid(msg: impl Into<String>) -> Failure {
    Failure(IssgeoStatus::IssgeoErrInvalidArgument, msg.into())
}

static QUIET_HOOK: Once = Once::new();

/// Run `f` with panics caught; map the outcome to a status and record the
/// message. The default panic hook would print to the host's stderr, so a
/// quiet one is installed once (it keeps the message for the status).
pub(crate) fn guard(f: impl FnOnce() -> FfiResult) -> i32 {
    QUIET_HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if std::env::var_os("ISSGEO_PANIC_TRACE").is_some() {
                previous(info);
            }
        }));
    });
    match catch_unwind(AssertUnwindSafe(|| in_pool(f))) {
        Ok(Ok(())) => {
            set_last_error("");
            IssgeoStatus::IssgeoOk as i32
        }
        Ok(Err(Failure(code, msg))) => {
            set_last_error(&msg);
            code as i32
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(&format!("internal error (please report): {what}"));
            IssgeoStatus::IssgeoErrPanic as i32
        }
    }
}

/// Check a pointer argument.
pub(crate) fn non_null<T>(p: *const T, name: &str) -> FfiResult<()> {
    if p.is_null() {
        Err(Failure(
            IssgeoStatus::IssgeoErrNullPointer,
            format!("{name} is NULL"),
        ))
    } else {
        Ok(())
    }
}

/// A NUL-terminated UTF-8 C string as a path.
///
/// # Safety
/// `p` must be NULL or point to a NUL-terminated string.
pub(crate) unsafe fn c_path(p: *const c_char, name: &str) -> FfiResult<PathBuf> {
    non_null(p, name)?;
    // SAFETY: non-NULL and NUL-terminated by the caller's contract.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str().map(PathBuf::from).map_err(|_| {
        Failure(
            IssgeoStatus::IssgeoErrUtf8,
            format!("{name} is not valid UTF-8"),
        )
    })
}

static POOL: Mutex<Option<Arc<rayon::ThreadPool>>> = Mutex::new(None);

/// Moves a closure that captures raw pointers into the pool's worker.
struct AssertSend<F>(F);
// SAFETY: `ThreadPool::install` blocks the calling thread until the closure
// has run, so the caller's pointers outlive their use on the worker, and the
// caller does not touch them meanwhile.
unsafe impl<F> Send for AssertSend<F> {}

fn in_pool<R: Send>(f: impl FnOnce() -> R) -> R {
    let pool = POOL.lock().ok().and_then(|p| p.clone());
    match pool {
        Some(p) => {
            let job = AssertSend(f);
            p.install(move || {
                let job = job;
                (job.0)()
            })
        }
        None => f(),
    }
}

/// Use `threads` worker threads for the library's parallel work (0 = one per
/// core, the default). Takes effect for calls that start after it returns.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_set_thread_count(threads: u32) -> i32 {
    guard(|| {
        if threads > 4096 {
            return Err(invalid(format!("thread count {threads} is over 4096")));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads as usize)
            .build()
            .map_err(|e| invalid(format!("cannot start {threads} threads: {e}")))?;
        let mut slot = POOL
            .lock()
            .map_err(|_| invalid("thread pool lock poisoned"))?;
        *slot = Some(Arc::new(pool));
        Ok(())
    })
}

/// Test hook: panics inside the guard, so that tests can check that no panic
/// reaches C and that `ISSGEO_ERR_PANIC` comes back. Does nothing else.
#[unsafe(no_mangle)]
pub extern "C" fn issgeo_debug_force_panic() -> i32 {
    guard(|| panic!("forced by issgeo_debug_force_panic"))
}
