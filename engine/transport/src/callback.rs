//! A C callback (function pointer + context + optional drop) made safe to call from
//! Zenoh's runtime threads and to tear down deterministically.
//!
//! `wait_callbacks()` on undeclare is an unstable zenoh API (and we take the crate with
//! default features off), so the guarantee "after undeclare returns, the callback is not
//! running and will never run again, and its context has been dropped" is built here:
//! each invocation holds a read lock; `close()` takes the write lock (waiting for running
//! invocations) and drops the context. Consequence: never undeclare an entity from inside
//! its own callback (it would wait for itself), and don't put from a callback to a key its
//! own subscriber matches in the same session (a nested read lock can deadlock against a
//! waiting undeclare).
use std::ffi::c_void;
use std::sync::{Arc, RwLock};

pub(crate) type DropFn = Option<unsafe extern "C" fn(ctx: *mut c_void)>;

pub(crate) struct CContext {
    pub ctx: *mut c_void,
    drop: DropFn,
}

// The C side promises (header) that ctx may be used from any thread.
unsafe impl Send for CContext {}
unsafe impl Sync for CContext {}

impl Drop for CContext {
    fn drop(&mut self) {
        if let Some(d) = self.drop {
            unsafe { d(self.ctx) };
        }
    }
}

#[derive(Clone)]
pub(crate) struct Guarded(Arc<RwLock<Option<CContext>>>);

impl Guarded {
    pub fn new(ctx: *mut c_void, drop: DropFn) -> Self {
        Guarded(Arc::new(RwLock::new(Some(CContext { ctx, drop }))))
    }

    /// Calls `f(ctx)` unless closed. A panic in a previous call poisons nothing we rely on.
    pub fn with<F: FnOnce(*mut c_void)>(&self, f: F) {
        let g = self.0.read().unwrap_or_else(|p| p.into_inner());
        if let Some(c) = g.as_ref() {
            f(c.ctx);
        }
    }

    /// Waits for running invocations, then drops the context (runs the C drop function).
    pub fn close(&self) {
        let taken = {
            let mut g = self.0.write().unwrap_or_else(|p| p.into_inner());
            g.take()
        };
        drop(taken);
    }
}
