//! Liveliness tokens: frazil/v1/engines/{id} exists while the engine process is alive,
//! and disappears on crash too (the router/peers drop it with the session).
use std::ffi::c_char;

use zenoh::liveliness::LivelinessToken;
use zenoh::Wait;

use crate::error::{c_str, guard, guard_void, out_ptr};
use crate::session::FzSession;

pub struct FzToken {
    inner: LivelinessToken,
}

#[no_mangle]
pub unsafe extern "C" fn fz_liveliness_declare(s: *const FzSession, key: *const c_char, out: *mut *mut FzToken) -> i32 {
    guard("fz_liveliness_declare", || {
        out_ptr(out, "out")?;
        let s = s.as_ref().ok_or("session is NULL")?;
        let key = c_str(key, "key")?.to_owned();
        let t = s.inner.liveliness().declare_token(key).wait().map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(FzToken { inner: t }));
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fz_liveliness_undeclare(t: *mut FzToken) {
    if t.is_null() {
        return;
    }
    guard_void("fz_liveliness_undeclare", || {
        let t = Box::from_raw(t);
        let _ = t.inner.undeclare().wait();
    });
}
