# A lab deployment: the console and PostgreSQL. `docker compose up -d`, then read the first
# admin password with `docker compose logs console | grep password`.
#
# The optional profile `dask` adds a Dask scheduler and two workers from the console's image,
# for campaigns larger than the console's machine; point the console at them:
#   LOADSIM_DASK_SCHEDULER=tcp://scheduler:8786 docker compose --profile dask up -d
# Without the profile (and the variable) campaigns run on a local cluster in the console.
x-loadsim-image: &loadsim-image
  image: loadsim
  build: .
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
    <<: *loadsim-image
    depends_on:
      db:
        condition: service_healthy
    environment:
      LOADSIM_DATABASE_URL: postgresql://loadsim:${LOADSIM_DB_PASSWORD}@db:5432/loadsim
      # empty (unset): campaigns on a local cluster; tcp://scheduler:8786 with the dask profile
      LOADSIM_DASK_SCHEDULER: ${LOADSIM_DASK_SCHEDULER:-}
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - console-data:/data
    # The worker asks for SCHED_FIFO and mlockall; grant them to the container.
    cap_add: [SYS_NICE, IPC_LOCK]
    ulimits:
      memlock: -1
      rtprio: 99
  scheduler:
    <<: *loadsim-image
    profiles: [dask]
    command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    ports:
      - "127.0.0.1:8787:8787"  # the Dask dashboard
  worker:
    <<: *loadsim-image
    profiles: [dask]
    depends_on: [scheduler]
    command: ["dask", "worker", "tcp://scheduler:8786"]
    deploy:
      replicas: 2
volumes:
  db-data:
  console-data:
