//! get: a query with a timeout whose replies are collected before returning.
//! Blocking and collected (not streamed) because the engine's uses are small and
//! synchronous: "give me work", "is the service there".
use std::ffi::c_char;
use std::time::Duration;

use zenoh::handlers::FifoChannelHandler;
use zenoh::Wait;

use crate::error::{bytes, c_str, guard, out_ptr};
use crate::session::FzSession;

struct Reply {
    key: String,
    data: Vec<u8>,
    is_error: bool,
}

pub struct FzReplies {
    replies: Vec<Reply>,
}

/// Queries `selector` ("key?params"), waiting at most timeout_ms for the replies.
/// `payload` may be NULL with len 0 (no payload). *out is always a (possibly empty) list
/// on success; free it with fz_replies_free.
#[no_mangle]
pub unsafe extern "C" fn fz_get(
    s: *const FzSession,
    selector: *const c_char,
    payload: *const u8,
    len: usize,
    timeout_ms: u32,
    out: *mut *mut FzReplies,
) -> i32 {
    guard("fz_get", || {
        out_ptr(out, "out")?;
        let s = s.as_ref().ok_or("session is NULL")?;
        let selector = c_str(selector, "selector")?.to_owned();
        let mut b = s.inner.get(selector).timeout(Duration::from_millis(timeout_ms as u64));
        if !payload.is_null() {
            b = b.payload(bytes(payload, len, "payload")?.to_vec());
        }
        let rx = b.wait().map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(collect(rx)));
        Ok(())
    })
}

/// Lists the liveliness tokens matching `key_expr` (e.g. frazil/v1/engines/*): one reply
/// per live token, its key in the reply key. Free with fz_replies_free.
#[no_mangle]
pub unsafe extern "C" fn fz_liveliness_get(
    s: *const FzSession,
    key_expr: *const c_char,
    timeout_ms: u32,
    out: *mut *mut FzReplies,
) -> i32 {
    guard("fz_liveliness_get", || {
        out_ptr(out, "out")?;
        let s = s.as_ref().ok_or("session is NULL")?;
        let key = c_str(key_expr, "key_expr")?.to_owned();
        let rx = s
            .inner
            .liveliness()
            .get(key)
            .timeout(Duration::from_millis(timeout_ms as u64))
            .wait()
            .map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(collect(rx)));
        Ok(())
    })
}

fn collect(rx: FifoChannelHandler<zenoh::query::Reply>) -> FzReplies {
    let mut replies = Vec::new();
    // The channel closes when every queryable answered or the timeout passed.
    while let Ok(r) = rx.recv() {
        match r.result() {
            Ok(sample) => replies.push(Reply {
                key: sample.key_expr().as_str().to_owned(),
                data: sample.payload().to_bytes().into_owned(),
                is_error: false,
            }),
            Err(err) => replies.push(Reply {
                key: String::new(),
                data: err.payload().to_bytes().into_owned(),
                is_error: true,
            }),
        }
    }
    FzReplies { replies }
}

#[no_mangle]
pub unsafe extern "C" fn fz_replies_count(r: *const FzReplies) -> usize {
    r.as_ref().map_or(0, |r| r.replies.len())
}

/// Reply i: key (not NUL-terminated, empty for an error reply), data, and whether it is an
/// error reply. Pointers stay valid until fz_replies_free.
#[no_mangle]
pub unsafe extern "C" fn fz_replies_at(
    r: *const FzReplies,
    i: usize,
    key: *mut *const c_char,
    key_len: *mut usize,
    data: *mut *const u8,
    len: *mut usize,
    is_error: *mut i32,
) -> i32 {
    guard("fz_replies_at", || {
        let r = r.as_ref().ok_or("replies is NULL")?;
        let x = r.replies.get(i).ok_or_else(|| format!("index {i} out of range {}", r.replies.len()))?;
        if !key.is_null() {
            *key = x.key.as_ptr() as *const c_char;
        }
        if !key_len.is_null() {
            *key_len = x.key.len();
        }
        if !data.is_null() {
            *data = x.data.as_ptr();
        }
        if !len.is_null() {
            *len = x.data.len();
        }
        if !is_error.is_null() {
            *is_error = x.is_error as i32;
        }
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fz_replies_free(r: *mut FzReplies) {
    if !r.is_null() {
        drop(Box::from_raw(r));
    }
}
