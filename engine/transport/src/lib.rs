//! frazil_zenoh: a thin C ABI over the official `zenoh` crate, so the C++ engine can use
//! Zenoh without zenoh-c (which no reachable registry carries). The header is
//! include/frazil/zenoh_c_abi.h; the C++ RAII wrapper is include/frazil/zenoh.hpp.
//!
//! Conventions of every exported function (the header repeats them):
//! - functions that can fail return 0 on success and -1 on failure, after which
//!   `fz_last_error()` gives a message (thread-local, so concurrent callers don't clobber it);
//! - no panic crosses the ABI: each body runs under `catch_unwind` and a panic becomes an error;
//! - handles are boxes owned by the caller until the matching close/undeclare/free call;
//! - strings in are NUL-terminated UTF-8; byte buffers are (pointer, length) and are copied
//!   in before the call returns, so the caller may reuse them at once.
#![allow(clippy::missing_safety_doc)]

mod callback;
mod error;
mod get;
mod liveliness;
mod publisher;
mod queryable;
mod session;
mod subscriber;
