# The job service (FastAPI, uvicorn): `frazil-service serve`. Two stages: `build` has the
# compilers and the project's set-up (scripts/setup-system.sh, the script `make setup`
# runs and CI exercises), makes the venv and the engine's validator; the runtime stage
# has Python, the validator's shared libraries, the venv and the app, and no compilers,
# no build tools and no test tools.
FROM debian:12 AS build
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates curl sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh
# Only the service's runtime packages (docker/requirements-service.txt), at
# requirements.lock's versions; the project's packages editable, so that they find
# proto/ beside them as in the checkout. The client's distribution is there for frazil_api,
# the REST models the service answers with (issue 30).
RUN python3 -m venv /src/.venv \
 && /src/.venv/bin/pip install -q --no-deps -c requirements.lock pip setuptools \
 && /src/.venv/bin/pip install -q --no-deps -c requirements.lock -r docker/requirements-service.txt \
 && /src/.venv/bin/pip install -q --no-deps --no-build-isolation -e proto/python -e client -e service \
 && /src/.venv/bin/pip check
# The engine's validator checks every job the service accepts (docs/service.md, "Job
# documents"); the core alone, no Zenoh transport.
RUN cmake -S engine -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DFRAZIL_WITH_ZENOH=OFF \
 && cmake --build /build --target frazil-engine

FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends python3 libhdf5-103-1 libhdf5-hl-100 libgomp1 \
    ca-certificates && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY --from=build /src/.venv /src/.venv
COPY --from=build /build/bin/frazil-engine /usr/local/bin/frazil-engine
COPY proto /src/proto
COPY client /src/client
COPY service /src/service
ENV PATH=/src/.venv/bin:$PATH FRAZIL_DATA_DIR=/data FRAZIL_ENGINE_BIN=/usr/local/bin/frazil-engine
VOLUME /data
EXPOSE 8000
ENTRYPOINT ["frazil-service", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "/data"]
