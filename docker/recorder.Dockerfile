# The viewer bridge: records every job to /data/jobs/{id}/recording.rrd.
FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh && make venv
ENV PATH=/src/.venv/bin:$PATH
VOLUME /data
ENTRYPOINT ["frazil-record", "--zenoh", "/src/docker/zenoh-client.json5", "--all", "--data", "/data"]
