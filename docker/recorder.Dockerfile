# The viewer bridge: records every job to /data/jobs/{id}/recording.rrd.
FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh && make venv
ENV PATH=/src/.venv/bin:$PATH
VOLUME /data
# The recorder role's config and certificate, made in the data volume (docs/security.md).
ENTRYPOINT ["frazil-record", "--zenoh", "/data/zenoh-recorder.json5", "--all", "--data", "/data"]
