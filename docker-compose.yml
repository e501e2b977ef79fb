# One service: the API, dashboard and WebSocket on 8000, the viser scene on 8080.
# Inside the container the service listens on all interfaces, so it steers only with a token:
#   AGV_TWIN_TOKEN=$(openssl rand -hex 16) docker compose up --build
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
