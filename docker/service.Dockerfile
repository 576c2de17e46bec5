# The job service (FastAPI, uvicorn): `frazil-service serve`.
FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh && make venv
# The engine's validator checks every job the service accepts (docs/service.md, "Job
# documents"); the core alone, no Zenoh transport.
RUN cmake -S engine -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DFRAZIL_WITH_ZENOH=OFF \
 && cmake --build build --target frazil-engine
ENV PATH=/src/.venv/bin:$PATH FRAZIL_DATA_DIR=/data FRAZIL_ENGINE_BIN=/src/build/bin/frazil-engine
VOLUME /data
EXPOSE 8000
ENTRYPOINT ["frazil-service", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "/data"]
