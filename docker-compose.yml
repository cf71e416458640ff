# PostgreSQL + the API (no embedded worker) + 2 worker processes.
#   ADMIN_TOKEN=... API_KEYS=name:key docker compose up --build        then   curl localhost:8000/readyz
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: uavplan
      POSTGRES_PASSWORD: uavplan
      POSTGRES_DB: uavplan
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U uavplan"]
      interval: 5s
      retries: 10

  api:
    build: .
    command: ["uavplan", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    environment: &env
      DATABASE_URL: postgresql+psycopg://uavplan:uavplan@db:5432/uavplan
      ADMIN_TOKEN: ${ADMIN_TOKEN:-}
      API_KEYS: ${API_KEYS:-}
      WEIGHTS_DIR: /app/weights
    volumes:
      - weights:/app/weights
    ports:
      - "8000:8000"
    depends_on:
      db:
        condition: service_healthy

  worker:
    build: .
    command: ["uavplan", "worker"]
    environment: *env
    volumes:
      - weights:/app/weights
    deploy:
      replicas: 2
    healthcheck:
      disable: true
    depends_on:
      db:
        condition: service_healthy

volumes:
  pgdata:
  weights:
