# A shared lab server: a Zenoh router, PostgreSQL, the service, N engine workers and the
# recorder, sharing one data volume (workers write results there; the service serves them).
#   docker compose --env-file docker/frazil.env -f docker/compose.yaml up -d --scale engine=4
#   docker compose -f docker/compose.yaml exec service frazil-service users add alice
# The Zenoh fabric is closed (docs/security.md): the one-shot `fabric` container makes the
# CA and the role certificates in the volume (0600), the router's config with the roles'
# access control, and the engine and recorder configs; the router listens on TLS only and
# every other container joins with its own role's certificate. Rotate with
#   docker compose -f docker/compose.yaml run --rm fabric frazil-service fabric rotate --data /data
# Secrets come from docker/frazil.env (copy docker/frazil.env.example, set a password,
# chmod 600); FRAZIL_ENGINE_THREADS there (read through --env-file) is each engine
# replica's thread count (replicas x threads <= the host's cores).
name: frazil
services:
  fabric:
    build: {context: .., dockerfile: docker/service.Dockerfile}
    entrypoint: ["sh", "-c"]
    command:
      - >-
        frazil-service fabric router-config --data /data --name zenohd --listen tls/0.0.0.0:7447
        --out /data/zenoh-router.json5 &&
        frazil-service fabric configs --data /data --zenoh-connect tls/zenohd:7447
    environment:
      FRAZIL_FABRIC_HOSTS: zenohd
    volumes:
      - results:/data
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/data/zenoh-router.json5"]
    volumes:
      - results:/data:ro
    depends_on:
      fabric: {condition: service_completed_successfully}
    restart: unless-stopped
  postgres:
    image: postgres:15
    env_file: [frazil.env]  # POSTGRES_USER, POSTGRES_PASSWORD, POSTGRES_DB
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U \"$$POSTGRES_USER\" -d \"$$POSTGRES_DB\""]
      interval: 5s
      timeout: 5s
      retries: 12
    restart: unless-stopped
  service:
    build: {context: .., dockerfile: docker/service.Dockerfile}
    env_file: [frazil.env]  # FRAZIL_DATABASE_URL (with the password)
    environment:
      FRAZIL_ZENOH_CONNECT: tls/zenohd:7447
      FRAZIL_FABRIC_HOSTS: zenohd
      FRAZIL_AUTH: "on"
      FRAZIL_RECORD: "off"  # the recorder runs as its own container below
    ports: ["8000:8000"]
    volumes:
      - results:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s
    depends_on:
      zenohd: {condition: service_started}
      postgres: {condition: service_healthy}
    restart: unless-stopped
  engine:
    build: {context: .., dockerfile: docker/engine.Dockerfile}
    command: ["--threads", "${FRAZIL_ENGINE_THREADS:-1}"]
    volumes:
      - results:/data
    depends_on:
      service: {condition: service_healthy}
    stop_grace_period: 60s
    deploy:
      replicas: 2
    restart: unless-stopped
  recorder:
    build: {context: .., dockerfile: docker/recorder.Dockerfile}
    volumes:
      - results:/data
    depends_on:
      service: {condition: service_healthy}
    restart: unless-stopped
volumes:
  results:
  pgdata:
