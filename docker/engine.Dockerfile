# The engine worker: `frazil-engine serve`, one per container; scale with compose.
# Build steps are the project's own set-up (scripts/setup-system.sh, the same script
# `make setup` runs and CI exercises), then `make build`.
FROM debian:12 AS build
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates curl sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh && make build BUILD_DIR=/build

FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends libhdf5-103-1 libhdf5-hl-100 libgomp1 \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /build/bin/frazil-engine /usr/local/bin/frazil-engine
VOLUME /data
# SIGTERM checkpoints the running job and hands it back to the queue (docs/engine.md).
STOPSIGNAL SIGTERM
# /data is this worker's own (no shared DATA: its files travel over the fabric). The engine
# role's certificate and config come from compose's `fabric` container, in a volume
# mounted read-only at /fabric/engine (docs/security.md).
ENTRYPOINT ["frazil-engine", "serve", "--zenoh", "/fabric/engine/zenoh-engine.json5", "--data", "/data"]
