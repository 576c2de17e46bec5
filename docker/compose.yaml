# A shared lab server: a Zenoh router, PostgreSQL, the service, N engine workers and the
# recorder. Only the service and the recorder have the data volume; each worker has a
# volume of its own (the image's /data), and its files travel over the fabric
# (docs/service.md, "Several hosts"), as they would from another machine.
#   docker compose --env-file docker/frazil.env -f docker/compose.yaml up -d --scale engine=4
#   docker compose -f docker/compose.yaml exec service frazil-service users add alice
# The Zenoh fabric is closed (docs/security.md): the one-shot `fabric` container makes the
# CA and the role certificates in the volume (0600), the router's config with the roles'
# access control (in a volume of the router's own), the engines' certificate (in another,
# read-only to the engines), and the recorder's config; the router listens on QUIC
# (mutual TLS; docs/security.md says why QUIC) and every other container joins with
# its own role's certificate. Rotate with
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
        frazil-service fabric issue router --data /data --out /fabric/router --name zenohd
        --listen quic/0.0.0.0:7447 &&
        frazil-service fabric issue engine --data /data --out /fabric/engine --connect quic/zenohd:7447 &&
        frazil-service fabric configs --data /data --zenoh-connect quic/zenohd:7447
    environment:
      FRAZIL_FABRIC_HOSTS: zenohd
    volumes:
      - results:/data
      - router-fabric:/fabric/router
      - engine-fabric:/fabric/engine
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/fabric/router/zenoh-router.json5"]
    volumes:
      - router-fabric:/fabric/router:ro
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
      FRAZIL_ZENOH_CONNECT: quic/zenohd:7447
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
    # No results volume: /data is the image's VOLUME, one per replica.
    volumes:
      - engine-fabric:/fabric/engine:ro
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
  router-fabric:
  engine-fabric:
