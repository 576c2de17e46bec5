//! Declared publishers: the engine's frame and stats streams.
use std::ffi::c_char;

use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

use crate::error::{bytes, c_str, guard, guard_void, out_ptr};
use crate::session::FzSession;

pub struct FzPublisher {
    inner: Publisher<'static>,
}

/// Mirrors fz_publisher_options in the header (plain ints for a stable C layout).
#[repr(C)]
pub struct FzPublisherOptions {
    /// 1: block the publisher when the network is congested (reliable streams: status, stats);
    /// 0: drop (frames: the newest frame is worth more than an old one).
    pub congestion_block: i32,
    /// Zenoh priority 1 (real time) .. 7 (background); 0 = default (5, data).
    pub priority: i32,
    /// 1: send at once without batching (small, latency-sensitive messages).
    pub express: i32,
}

pub(crate) fn congestion(o: &FzPublisherOptions) -> CongestionControl {
    if o.congestion_block != 0 {
        CongestionControl::Block
    } else {
        CongestionControl::Drop
    }
}

pub(crate) fn priority(p: i32) -> Result<Priority, String> {
    Ok(match p {
        0 | 5 => Priority::Data,
        1 => Priority::RealTime,
        2 => Priority::InteractiveHigh,
        3 => Priority::InteractiveLow,
        4 => Priority::DataHigh,
        6 => Priority::DataLow,
        7 => Priority::Background,
        _ => return Err(format!("priority {p} out of range 0..7")),
    })
}

#[no_mangle]
pub unsafe extern "C" fn fz_publisher_declare(
    s: *const FzSession,
    key: *const c_char,
    opts: *const FzPublisherOptions,
    out: *mut *mut FzPublisher,
) -> i32 {
    guard("fz_publisher_declare", || {
        out_ptr(out, "out")?;
        let s = s.as_ref().ok_or("session is NULL")?;
        let key = c_str(key, "key")?.to_owned();
        let mut b = s.inner.declare_publisher(key);
        if let Some(o) = opts.as_ref() {
            b = b
                .congestion_control(congestion(o))
                .priority(priority(o.priority)?)
                .express(o.express != 0);
        }
        let p = b.wait().map_err(|e| e.to_string())?;
        *out = Box::into_raw(Box::new(FzPublisher { inner: p }));
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fz_publisher_put(p: *const FzPublisher, data: *const u8, len: usize) -> i32 {
    guard("fz_publisher_put", || {
        let p = p.as_ref().ok_or("publisher is NULL")?;
        // One copy into a Zenoh buffer: the caller keeps ownership of its memory.
        let payload = bytes(data, len, "data")?.to_vec();
        p.inner.put(payload).wait().map_err(|e| e.to_string())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fz_publisher_undeclare(p: *mut FzPublisher) {
    if p.is_null() {
        return;
    }
    guard_void("fz_publisher_undeclare", || {
        let p = Box::from_raw(p);
        let _ = p.inner.undeclare().wait();
    });
}
