# Three stateless taskplace replicas sharing one PostgreSQL (README: "Running several replicas").
#   docker compose up --build      then   curl http://127.0.0.1:8081/readyz   (8082, 8083: the others)
# Any replica accepts, runs, streams, cancels and answers for any job; put a load balancer in front of
# 8081–8083 (or use one of them). `tests/compose.rs` checks this file against the server's flags.
name: taskplace

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: taskplace
      POSTGRES_PASSWORD: taskplace
      POSTGRES_DB: taskplace
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "taskplace", "-d", "taskplace"]
      interval: 5s
      timeout: 3s
      retries: 20

  replica-1:
    build: .
    image: taskplace
    command: ["serve"]
    environment:
      TASKPLACE_ADDR: 0.0.0.0:8080
      TASKPLACE_DATABASE_URL: postgres://taskplace:taskplace@postgres:5432/taskplace
      TASKPLACE_REPLICA_ID: replica-1
      TASKPLACE_LEASE_TTL: 30s
      TASKPLACE_MAX_ATTEMPTS: "3"
    depends_on:
      postgres:
        condition: service_healthy
    ports:
      - "8081:8080"
    healthcheck:
      test: ["CMD", "taskplace", "healthcheck", "--addr", "127.0.0.1:8080"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 30s

  replica-2:
    image: taskplace
    command: ["serve"]
    environment:
      TASKPLACE_ADDR: 0.0.0.0:8080
      TASKPLACE_DATABASE_URL: postgres://taskplace:taskplace@postgres:5432/taskplace
      TASKPLACE_REPLICA_ID: replica-2
      TASKPLACE_LEASE_TTL: 30s
      TASKPLACE_MAX_ATTEMPTS: "3"
    depends_on:
      postgres:
        condition: service_healthy
      replica-1:
        condition: service_started
    ports:
      - "8082:8080"
    healthcheck:
      test: ["CMD", "taskplace", "healthcheck", "--addr", "127.0.0.1:8080"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 30s

  replica-3:
    image: taskplace
    command: ["serve"]
    environment:
      TASKPLACE_ADDR: 0.0.0.0:8080
      TASKPLACE_DATABASE_URL: postgres://taskplace:taskplace@postgres:5432/taskplace
      TASKPLACE_REPLICA_ID: replica-3
      TASKPLACE_LEASE_TTL: 30s
      TASKPLACE_MAX_ATTEMPTS: "3"
    depends_on:
      postgres:
        condition: service_healthy
      replica-1:
        condition: service_started
    ports:
      - "8083:8080"
    healthcheck:
      test: ["CMD", "taskplace", "healthcheck", "--addr", "127.0.0.1:8080"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 30s

volumes:
  pgdata:
