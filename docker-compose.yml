# One service: the API, dashboard and WebSocket on 8000, the viser scene on 8080.
# Inside the container the service listens on all interfaces, so it steers only with a token:
#   AGV_TWIN_TOKEN=$(openssl rand -hex 16) docker compose up --build
#
# The `sweep` profile adds a Dask cluster for the experiments, from the same image: a scheduler
# on 8786 (published on the host's loopback) and two workers of one thread each. Started only
# when asked for:
#   AGV_TWIN_TOKEN=$(openssl rand -hex 16) docker compose --profile sweep up --build -d
#   agv-twin experiment table3 --executor dask --scheduler tcp://127.0.0.1:8786
x-sweep-worker: &sweep-worker
  build: .
  image: agv-twin:0.1.0
  profiles: [sweep]
  # One thread per worker: a run is single-threaded Python; workers, not threads, add cores.
  command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1", "--no-dashboard"]
  depends_on: [scheduler]
  restart: unless-stopped

services:
  agv-twin:
    build: .
    image: agv-twin:0.1.0
    command: ["agv-twin", "serve"]
    environment:
      AGV_TWIN_HOST: 0.0.0.0
      AGV_TWIN_API_PORT: "8000"
      AGV_TWIN_VISER_PORT: "8080"
      AGV_TWIN_SEED: "${AGV_TWIN_SEED:-0}"
      AGV_TWIN_SPEED: "${AGV_TWIN_SPEED:-1}"
      AGV_TWIN_TOKEN: "${AGV_TWIN_TOKEN:?set AGV_TWIN_TOKEN: off loopback the service steers only with a token}"
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3).status != 200)"
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
    restart: unless-stopped

  scheduler:
    build: .
    image: agv-twin:0.1.0
    profiles: [sweep]
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    ports:
      # Loopback only: a Dask scheduler runs whatever code its clients send it.
      - "127.0.0.1:8786:8786"
    restart: unless-stopped

  worker-1:
    <<: *sweep-worker

  worker-2:
    <<: *sweep-worker
