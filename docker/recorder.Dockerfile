# The viewer bridge: records every job to /data/jobs/{id}/recording.rrd. Two stages:
# `build` has the project's set-up (scripts/setup-system.sh, the script `make setup` runs
# and CI exercises) and makes the venv; the runtime stage has Python, the venv and the
# app, and no compilers, no build tools and no test tools.
FROM debian:12 AS build
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates curl sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh
# Only the recorder's runtime packages (docker/requirements-recorder.txt), at
# requirements.lock's versions; the project's packages editable, so that they find
# proto/ beside them as in the checkout.
RUN python3 -m venv /src/.venv \
 && /src/.venv/bin/pip install -q --no-deps -c requirements.lock pip setuptools \
 && /src/.venv/bin/pip install -q --no-deps -c requirements.lock -r docker/requirements-recorder.txt \
 && /src/.venv/bin/pip install -q --no-deps --no-build-isolation -e proto/python -e viewer \
 && /src/.venv/bin/pip check

FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends python3 ca-certificates \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY --from=build /src/.venv /src/.venv
COPY proto /src/proto
COPY viewer /src/viewer
ENV PATH=/src/.venv/bin:$PATH
VOLUME /data
# The recorder role's config and certificate, made in the data volume (docs/security.md).
ENTRYPOINT ["frazil-record", "--zenoh", "/data/zenoh-recorder.json5", "--all", "--data", "/data"]
