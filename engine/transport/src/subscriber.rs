//! Subscribers with a C callback.
use std::ffi::{c_char, c_void};

use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::callback::{DropFn, Guarded};
use crate::error::{c_str, guard, guard_void, out_ptr};
use crate::session::FzSession;

pub type FzSampleCallback =
    unsafe extern "C" fn(ctx: *mut c_void, key: *const c_char, key_len: usize, data: *const u8, len: usize);

pub struct FzSubscriber {
    inner: Option<Subscriber<()>>,
    cb: Guarded,
}

#[no_mangle]
pub unsafe extern "C" fn fz_subscriber_declare(
    s: *const FzSession,
    key: *const c_char,
    cb: Option<FzSampleCallback>,
    ctx: *mut c_void,
    drop: DropFn,
    out: *mut *mut FzSubscriber,
) -> i32 {
    // The context is ours from here on, success or not: drop it on every error path.
    let guarded = Guarded::new(ctx, drop);
    let g2 = guarded.clone();
    let rc = guard("fz_subscriber_declare", || {
        out_ptr(out, "out")?;
        let s = s.as_ref().ok_or("session is NULL")?;
        let cb = cb.ok_or("callback is NULL")?;
        let key = c_str(key, "key")?.to_owned();
        let g = guarded.clone();
        let sub = s
            .inner
            .declare_subscriber(key)
            .callback(move |sample: Sample| {
                let k = sample.key_expr().as_str();
                // Contiguous view without a copy when Zenoh received it in one slice.
                let data = sample.payload().to_bytes();
                g.with(|ctx| cb(ctx, k.as_ptr() as *const c_char, k.len(), data.as_ptr(), data.len()));
            })
            .wait()
            .map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(FzSubscriber { inner: Some(sub), cb: guarded.clone() }));
        Ok(())
    });
    if rc != 0 {
        g2.close();
    }
    rc
}

/// Undeclares; when it returns the callback is not running and its ctx has been dropped.
#[no_mangle]
pub unsafe extern "C" fn fz_subscriber_undeclare(p: *mut FzSubscriber) {
    if p.is_null() {
        return;
    }
    guard_void("fz_subscriber_undeclare", || {
        let mut p = Box::from_raw(p);
        if let Some(s) = p.inner.take() {
            let _ = s.undeclare().wait();
        }
        p.cb.close();
    });
}
