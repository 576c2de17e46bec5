# The job service (FastAPI, uvicorn): `frazil-service serve`.
FROM debian:12
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git ca-certificates sudo
WORKDIR /src
COPY . .
RUN bash scripts/setup-system.sh && make venv
ENV PATH=/src/.venv/bin:$PATH FRAZIL_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
ENTRYPOINT ["frazil-service", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "/data"]
