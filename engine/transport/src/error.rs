//! Error reporting across the C ABI: a thread-local last-error string.
use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

pub(crate) fn set_last_error(msg: impl std::fmt::Display) {
    // Interior NULs would truncate the C string silently; replace them instead.
    let text = msg.to_string().replace('\0', "\\0");
    let c = CString::new(text).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs `f`, turning an `Err` or a panic into -1 plus a last-error message, success into 0.
pub(crate) fn guard<F>(what: &str, f: F) -> i32
where
    F: FnOnce() -> Result<(), String>,
{
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => 0,
        Ok(Err(e)) => {
            set_last_error(format!("{what}: {e}"));
            -1
        }
        Err(p) => {
            let detail = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(format!("{what}: panic: {detail}"));
            -1
        }
    }
}

/// Like `guard` for functions that cannot report an error (close, undeclare, free):
/// a panic is recorded and swallowed rather than aborting the C++ process.
pub(crate) fn guard_void<F: FnOnce()>(what: &str, f: F) {
    let _ = guard(what, || {
        f();
        Ok(())
    });
}

/// A NUL-terminated C string as &str; errors name the argument.
pub(crate) unsafe fn c_str<'a>(p: *const c_char, name: &str) -> Result<&'a str, String> {
    if p.is_null() {
        return Err(format!("{name} is NULL"));
    }
    CStr::from_ptr(p).to_str().map_err(|e| format!("{name} is not UTF-8: {e}"))
}

/// (pointer, length) as a byte slice; NULL is allowed only with length 0.
pub(crate) unsafe fn bytes<'a>(p: *const u8, len: usize, name: &str) -> Result<&'a [u8], String> {
    if len == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(format!("{name} is NULL with length {len}"));
    }
    Ok(std::slice::from_raw_parts(p, len))
}

pub(crate) fn out_ptr<T>(out: *mut *mut T, name: &str) -> Result<(), String> {
    if out.is_null() {
        Err(format!("{name} (out parameter) is NULL"))
    } else {
        Ok(())
    }
}

/// The message of the last failed call on this thread; empty if none. Valid until the
/// next fz_* call on the same thread.
#[no_mangle]
pub extern "C" fn fz_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}
