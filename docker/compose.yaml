# A shared lab server: a Zenoh router, PostgreSQL, the service, N engine workers and the
# recorder, sharing one data volume (workers write results there; the service serves them).
#   docker compose -f docker/compose.yaml up -d --scale engine=4
#   docker compose -f docker/compose.yaml exec service frazil-service users add alice
# The Zenoh fabric is closed (docs/security.md): the one-shot `fabric` container makes the
# CA and the role certificates in the volume (0600), the router's config with the roles'
# access control, and the engine and recorder configs; the router listens on TLS only and
# every other container joins with its own role's certificate. Rotate with
#   docker compose -f docker/compose.yaml run --rm fabric frazil-service fabric rotate --data /data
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
    environment:
      POSTGRES_USER: frazil
      POSTGRES_PASSWORD: frazil
      POSTGRES_DB: frazil
    volumes:
      - pgdata:/var/lib/postgresql/data
    restart: unless-stopped
  service:
    build: {context: .., dockerfile: docker/service.Dockerfile}
    environment:
      FRAZIL_DATABASE_URL: postgresql+psycopg://frazil:frazil@postgres:5432/frazil
      FRAZIL_ZENOH_CONNECT: tls/zenohd:7447
      FRAZIL_FABRIC_HOSTS: zenohd
      FRAZIL_AUTH: "on"
      FRAZIL_RECORD: "off"  # the recorder runs as its own container below
    ports: ["8000:8000"]
    volumes:
      - results:/data
    depends_on: [zenohd, postgres]
    restart: unless-stopped
  engine:
    build: {context: .., dockerfile: docker/engine.Dockerfile}
    volumes:
      - results:/data
    depends_on: [zenohd]
    stop_grace_period: 60s
    deploy:
      replicas: 2
    restart: unless-stopped
  recorder:
    build: {context: .., dockerfile: docker/recorder.Dockerfile}
    volumes:
      - results:/data
    depends_on: [zenohd]
    restart: unless-stopped
volumes:
  results:
  pgdata:
