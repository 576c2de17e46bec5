/* C ABI of frazil_zenoh (engine/transport/src), a thin layer over the official Rust
 * `zenoh` crate 1.10.2. It exists because zenoh-c is not available to this project;
 * C++ code should use the RAII wrapper frazil/zenoh.hpp instead of these functions.
 *
 * Conventions:
 *  - Functions returning int return 0 on success, -1 on failure; fz_last_error() then
 *    describes the failure (thread-local; valid until the next fz_* call on the thread).
 *  - Handles (fz_session, fz_publisher, ...) are owned by the caller until passed to
 *    their close/undeclare/free function; NULL is accepted there and ignored.
 *  - Input strings are NUL-terminated UTF-8. Byte buffers are copied before the call
 *    returns. Strings handed to callbacks are NOT NUL-terminated: use the lengths.
 *  - Callbacks run on Zenoh's threads, possibly concurrently; ctx must tolerate that.
 *    drop(ctx), if not NULL, runs exactly once: when the entity is undeclared, or at once
 *    if the declaration fails. After undeclare returns, the callback is not running and
 *    never runs again. Never undeclare an entity from inside its own callback (deadlock).
 *  - Closing a session before its entities is allowed, but their handles stay allocated:
 *    still undeclare/free each of them (the wrapper's destructors do).
 */
#ifndef FRAZIL_ZENOH_C_ABI_H
#define FRAZIL_ZENOH_C_ABI_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct FzSession fz_session;
typedef struct FzPublisher fz_publisher;
typedef struct FzSubscriber fz_subscriber;
typedef struct FzQueryable fz_queryable;
typedef struct FzQuery fz_query;
typedef struct FzReplies fz_replies;
typedef struct FzToken fz_token;

typedef void (*fz_drop_fn)(void* ctx);
typedef void (*fz_sample_cb)(void* ctx, const char* key, size_t key_len, const uint8_t* data, size_t len);
/* The query is valid only during the callback; reply from inside it. */
typedef void (*fz_query_cb)(void* ctx, fz_query* query);

typedef struct fz_publisher_options {
  int32_t congestion_block; /* 1: block when congested (lossless); 0: drop (frames) */
  int32_t priority;         /* 1 (real time) .. 7 (background); 0 = default (5) */
  int32_t express;          /* 1: no batching */
} fz_publisher_options;

/* Errors and logging */
const char* fz_last_error(void);
int fz_init_log(const char* fallback_level);

/* Session: json5 is a Zenoh configuration (NULL or "" = defaults). The first open sets
 * SIGPIPE to ignored if it was at its default (as Rust's own start code does), so a write
 * on a link whose peer has gone fails with EPIPE instead of killing the process. */
int fz_session_open(const char* json5, fz_session** out);
void fz_session_close(fz_session* s);
int fz_session_zid(const fz_session* s, char* buf, size_t cap);
/* One-shot put; opts as for a publisher (NULL: Zenoh's defaults, which drop under congestion). */
int fz_put(const fz_session* s, const char* key, const uint8_t* data, size_t len, const fz_publisher_options* opts);

/* Publisher (opts may be NULL: defaults) */
int fz_publisher_declare(const fz_session* s, const char* key, const fz_publisher_options* opts,
                         fz_publisher** out);
int fz_publisher_put(const fz_publisher* p, const uint8_t* data, size_t len);
void fz_publisher_undeclare(fz_publisher* p);

/* Subscriber */
int fz_subscriber_declare(const fz_session* s, const char* key, fz_sample_cb cb, void* ctx, fz_drop_fn drop,
                          fz_subscriber** out);
void fz_subscriber_undeclare(fz_subscriber* sub);

/* Queryable (complete: 1 if it answers every key its expression covers) */
int fz_queryable_declare(const fz_session* s, const char* key, int32_t complete, fz_query_cb cb, void* ctx,
                         fz_drop_fn drop, fz_queryable** out);
void fz_queryable_undeclare(fz_queryable* q);
const char* fz_query_key(const fz_query* q, size_t* len);
const char* fz_query_parameters(const fz_query* q, size_t* len);
const uint8_t* fz_query_payload(const fz_query* q, size_t* len); /* NULL if none */
/* key NULL: reply on the query's own key expression */
int fz_query_reply(const fz_query* q, const char* key, const uint8_t* data, size_t len);
int fz_query_reply_err(const fz_query* q, const uint8_t* data, size_t len);

/* Get: blocks until all replies arrived or timeout_ms passed; payload may be NULL. */
int fz_get(const fz_session* s, const char* selector, const uint8_t* payload, size_t len, uint32_t timeout_ms,
           fz_replies** out);
size_t fz_replies_count(const fz_replies* r);
int fz_replies_at(const fz_replies* r, size_t i, const char** key, size_t* key_len, const uint8_t** data,
                  size_t* len, int32_t* is_error);
void fz_replies_free(fz_replies* r);

/* Liveliness */
int fz_liveliness_declare(const fz_session* s, const char* key, fz_token** out);
void fz_liveliness_undeclare(fz_token* t);
/* One reply per live token matching key_expr (reply key = token key). */
int fz_liveliness_get(const fz_session* s, const char* key_expr, uint32_t timeout_ms, fz_replies** out);

#ifdef __cplusplus
}
#endif

#endif /* FRAZIL_ZENOH_C_ABI_H */
