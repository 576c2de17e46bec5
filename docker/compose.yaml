# A shared lab server: a Zenoh router, PostgreSQL, the service, N engine workers and the
# recorder, sharing one data volume (workers write results there; the service serves them).
#   docker compose -f docker/compose.yaml up -d --scale engine=4
#   docker compose -f docker/compose.yaml exec service frazil-service users add alice
name: frazil
services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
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
      FRAZIL_ZENOH_CONNECT: tcp/zenohd:7447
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
