//! Session open/close and one-shot put.
use std::ffi::c_char;
use zenoh::{Config, Session, Wait};

use crate::error::{bytes, c_str, guard, guard_void, out_ptr};
use crate::publisher::{congestion, priority, FzPublisherOptions};

pub struct FzSession {
    pub(crate) inner: Session,
}

/// Ignores SIGPIPE for the whole process, once, unless its host already handles it.
///
/// Zenoh writes its TLS and TCP links with `writev`, which has no MSG_NOSIGNAL: when the
/// other side has gone (a router restarting, a service closing its session) and the link
/// is written before its reader notices, the kernel sends SIGPIPE, whose default action
/// kills the process. A Rust binary never sees this, since Rust's own `main` ignores
/// SIGPIPE first; a C++ host of this library has no such start code, so the engine worker
/// died of signal 13 instead of reconnecting (zenoh-c had the same fault: its issue #294).
/// Ignored, the write fails with EPIPE, the link closes and Zenoh reconnects.
fn ignore_sigpipe() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        const SIGPIPE: i32 = 13; // Linux, every architecture this project builds for
        const SIG_DFL: usize = 0;
        const SIG_IGN: usize = 1;
        extern "C" {
            fn signal(signum: i32, handler: usize) -> usize;
        }
        // SAFETY: signal(2) with the two constant dispositions; a handler the host installed
        // before (anything but SIG_DFL) is put back at once.
        unsafe {
            let previous = signal(SIGPIPE, SIG_IGN);
            if previous != SIG_DFL {
                signal(SIGPIPE, previous);
            }
        }
    });
}

/// Opens a session from a JSON5 configuration (the zenohd/zenoh-python config format),
/// e.g. `{mode:'peer', listen:{endpoints:['tcp/127.0.0.1:7447']},
///        scouting:{multicast:{enabled:false}}}`. NULL or "" means the default config.
#[no_mangle]
pub unsafe extern "C" fn fz_session_open(json5: *const c_char, out: *mut *mut FzSession) -> i32 {
    guard("fz_session_open", || {
        out_ptr(out, "out")?;
        let text = if json5.is_null() { "" } else { c_str(json5, "json5")? };
        let config = if text.trim().is_empty() {
            Config::default()
        } else {
            Config::from_json5(text).map_err(|e| format!("bad config: {e}"))?
        };
        ignore_sigpipe();
        let s = zenoh::open(config).wait().map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(FzSession { inner: s }));
        Ok(())
    })
}

/// Closes the session (undeclaring whatever is still declared on it) and frees the handle.
/// Entities declared on it must still be undeclared/freed by their own calls afterwards.
#[no_mangle]
pub unsafe extern "C" fn fz_session_close(s: *mut FzSession) {
    if s.is_null() {
        return;
    }
    guard_void("fz_session_close", || {
        let s = Box::from_raw(s);
        // (CloseBuilder::timeout is unstable in 1.10.2; zenoh's own default bound applies.)
        let _ = s.inner.close().wait();
    });
}

/// This session's Zenoh id as a hex string into buf (NUL-terminated, truncated to cap).
#[no_mangle]
pub unsafe extern "C" fn fz_session_zid(s: *const FzSession, buf: *mut c_char, cap: usize) -> i32 {
    guard("fz_session_zid", || {
        let s = s.as_ref().ok_or("session is NULL")?;
        if buf.is_null() || cap == 0 {
            return Err("buf is NULL or cap is 0".into());
        }
        let z = s.inner.zid().to_string();
        let n = z.len().min(cap - 1);
        std::ptr::copy_nonoverlapping(z.as_ptr(), buf as *mut u8, n);
        *buf.add(n) = 0;
        Ok(())
    })
}

/// One-shot put without a declared publisher (an announcement, a busy status, a file
/// offer), with the key's QoS (proto/keys.md). `opts` NULL means Zenoh's defaults, which
/// for a put is to drop the message when the link's queue stays full for a millisecond.
#[no_mangle]
pub unsafe extern "C" fn fz_put(
    s: *const FzSession,
    key: *const c_char,
    data: *const u8,
    len: usize,
    opts: *const FzPublisherOptions,
) -> i32 {
    guard("fz_put", || {
        let s = s.as_ref().ok_or("session is NULL")?;
        let key = c_str(key, "key")?;
        let payload = bytes(data, len, "data")?.to_vec();
        let mut b = s.inner.put(key, payload);
        if let Some(o) = opts.as_ref() {
            b = b
                .congestion_control(congestion(o))
                .priority(priority(o.priority)?)
                .express(o.express != 0);
        }
        b.wait().map_err(|e| e.to_string())
    })
}

/// Enables Zenoh's own logging to stderr: RUST_LOG if set, else `fallback` (e.g. "warn").
/// Optional; call at most once, before fz_session_open.
#[no_mangle]
pub unsafe extern "C" fn fz_init_log(fallback: *const c_char) -> i32 {
    guard("fz_init_log", || {
        let level = if fallback.is_null() { "warn" } else { c_str(fallback, "fallback")? };
        zenoh::init_log_from_env_or(level);
        Ok(())
    })
}
