# Scale-out (issue 13): PostgreSQL and two dgcal instances on one database, on two ports.
# Any instance takes any request; jobs are claimed with FOR UPDATE SKIP LOCKED under leases,
# so each runs once, and a dead instance's jobs go to the other within job_lease_ms.
#
#   docker compose up --build
#   curl http://127.0.0.1:8081/readyz; curl http://127.0.0.1:8082/readyz
#
# Put a load balancer (or DNS) in front of 8081 and 8082 in production; add auth tokens
# (DGCAL_AUTH__TOKENS, config/default.toml) before exposing them.
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: dgcal
      POSTGRES_PASSWORD: dgcal
      POSTGRES_DB: dgcal
      # Byte-order collation, as SQLite compares (the schema also sets it per column).
      POSTGRES_INITDB_ARGS: --locale=C --encoding=UTF8
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "dgcal", "-d", "dgcal"]
      interval: 2s
      retries: 30

  dgcal-a:
    build: .
    depends_on:
      postgres:
        condition: service_healthy
    environment:
      DGCAL_DATABASE_URL: postgres://dgcal:dgcal@postgres:5432/dgcal
    ports:
      - "8081:8080"

  dgcal-b:
    build: .
    depends_on:
      postgres:
        condition: service_healthy
    environment:
      DGCAL_DATABASE_URL: postgres://dgcal:dgcal@postgres:5432/dgcal
    ports:
      - "8082:8080"

volumes:
  pgdata:
