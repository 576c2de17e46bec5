//! Queryables with a C callback that replies synchronously (latest_frame, work/request).
use std::borrow::Cow;
use std::ffi::{c_char, c_void};

use zenoh::query::{Query, Queryable};
use zenoh::Wait;

use crate::callback::{DropFn, Guarded};
use crate::error::{bytes, c_str, guard, guard_void, out_ptr};
use crate::session::FzSession;

/// Valid only during the queryable callback it is passed to: replies must be sent from
/// inside the callback (the query is finalised when the callback returns).
pub struct FzQuery {
    query: Query,
    payload: Option<Cow<'static, [u8]>>,
}

pub type FzQueryCallback = unsafe extern "C" fn(ctx: *mut c_void, query: *mut FzQuery);

pub struct FzQueryable {
    inner: Option<Queryable<()>>,
    cb: Guarded,
}

#[no_mangle]
pub unsafe extern "C" fn fz_queryable_declare(
    s: *const FzSession,
    key: *const c_char,
    complete: i32,
    cb: Option<FzQueryCallback>,
    ctx: *mut c_void,
    drop: DropFn,
    out: *mut *mut FzQueryable,
) -> i32 {
    let guarded = Guarded::new(ctx, drop);
    let g2 = guarded.clone();
    let rc = guard("fz_queryable_declare", || {
        out_ptr(out, "out")?;
        let s = s.as_ref().ok_or("session is NULL")?;
        let cb = cb.ok_or("callback is NULL")?;
        let key = c_str(key, "key")?.to_owned();
        let g = guarded.clone();
        let q = s
            .inner
            .declare_queryable(key)
            .complete(complete != 0)
            .callback(move |query: Query| {
                let payload = query.payload().map(|p| Cow::Owned(p.to_bytes().into_owned()));
                let mut fq = FzQuery { query, payload };
                g.with(|ctx| cb(ctx, &mut fq as *mut FzQuery));
            })
            .wait()
            .map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(FzQueryable { inner: Some(q), cb: guarded.clone() }));
        Ok(())
    });
    if rc != 0 {
        g2.close();
    }
    rc
}

#[no_mangle]
pub unsafe extern "C" fn fz_queryable_undeclare(p: *mut FzQueryable) {
    if p.is_null() {
        return;
    }
    guard_void("fz_queryable_undeclare", || {
        let mut p = Box::from_raw(p);
        if let Some(q) = p.inner.take() {
            let _ = q.undeclare().wait();
        }
        p.cb.close();
    });
}

/// The query's key expression (not NUL-terminated; length in *len).
#[no_mangle]
pub unsafe extern "C" fn fz_query_key(q: *const FzQuery, len: *mut usize) -> *const c_char {
    match q.as_ref() {
        Some(q) => {
            let k = q.query.key_expr().as_str();
            if !len.is_null() {
                *len = k.len();
            }
            k.as_ptr() as *const c_char
        }
        None => std::ptr::null(),
    }
}

/// The selector parameters, e.g. "engine_id=e1" (not NUL-terminated; may be empty).
#[no_mangle]
pub unsafe extern "C" fn fz_query_parameters(q: *const FzQuery, len: *mut usize) -> *const c_char {
    match q.as_ref() {
        Some(q) => {
            let p = q.query.parameters().as_str();
            if !len.is_null() {
                *len = p.len();
            }
            p.as_ptr() as *const c_char
        }
        None => std::ptr::null(),
    }
}

/// The query payload, or NULL (with *len = 0) when the query carried none.
#[no_mangle]
pub unsafe extern "C" fn fz_query_payload(q: *const FzQuery, len: *mut usize) -> *const u8 {
    let (p, n) = match q.as_ref().and_then(|q| q.payload.as_ref()) {
        Some(b) => (b.as_ptr(), b.len()),
        None => (std::ptr::null(), 0),
    };
    if !len.is_null() {
        *len = n;
    }
    p
}

/// Replies with data on `key` (NULL: the query's own key expression, valid when the query
/// asked for a concrete key).
#[no_mangle]
pub unsafe extern "C" fn fz_query_reply(q: *const FzQuery, key: *const c_char, data: *const u8, len: usize) -> i32 {
    guard("fz_query_reply", || {
        let q = q.as_ref().ok_or("query is NULL")?;
        let payload = bytes(data, len, "data")?.to_vec();
        let r = if key.is_null() {
            q.query.reply(q.query.key_expr().clone(), payload).wait()
        } else {
            q.query.reply(c_str(key, "key")?.to_owned(), payload).wait()
        };
        r.map_err(|e| e.to_string())
    })
}

/// Replies with an error payload (e.g. a UTF-8 message).
#[no_mangle]
pub unsafe extern "C" fn fz_query_reply_err(q: *const FzQuery, data: *const u8, len: usize) -> i32 {
    guard("fz_query_reply_err", || {
        let q = q.as_ref().ok_or("query is NULL")?;
        let payload = bytes(data, len, "data")?.to_vec();
        q.query.reply_err(payload).wait().map_err(|e| e.to_string())
    })
}
