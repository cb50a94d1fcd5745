# A lab deployment: the console and PostgreSQL. `docker compose up -d`, then read the first
# admin password with `docker compose logs console | grep password`.
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: loadsim
      POSTGRES_PASSWORD: ${LOADSIM_DB_PASSWORD:?set LOADSIM_DB_PASSWORD}
      POSTGRES_DB: loadsim
    volumes:
      - db-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U loadsim -d loadsim"]
      interval: 5s
      timeout: 3s
      retries: 20
  console:
    build: .
    depends_on:
      db:
        condition: service_healthy
    environment:
      LOADSIM_DATABASE_URL: postgresql://loadsim:${LOADSIM_DB_PASSWORD}@db:5432/loadsim
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - console-data:/data
    # The worker asks for SCHED_FIFO and mlockall; grant them to the container.
    cap_add: [SYS_NICE, IPC_LOCK]
    ulimits:
      memlock: -1
      rtprio: 99
volumes:
  db-data:
  console-data:
