# A SITL swarm flown by the ground station, with the REST API on port 8000:
#   export SWARM_API_TOKEN=$(python -c "import secrets; print(secrets.token_hex(16))")
#   docker compose up
#   curl -X POST -H "Authorization: Bearer $SWARM_API_TOKEN" -H "Content-Type: application/json" \
#        -d '{"goal": {"north_m": 0, "east_m": 150, "alt_m": 10}}' http://127.0.0.1:8000/missions
# The same topology as `swarm up` (three case II vehicles on ports 14561-14563), with the
# Zenoh mesh through the eclipse/zenoh router instead of an embedded peer.
name: swarm-gcs

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    restart: unless-stopped

  sitl:
    build: .
    command: ["sitl", "--count", "3", "--base-port", "14561", "--scenario", "case2", "--bind", "0.0.0.0"]
    healthcheck:
      test: ["CMD", "swarm", "ping", "udpout:127.0.0.1:14561-14563", "--timeout", "5"]
      interval: 10s
      timeout: 8s
      retries: 6
      start_period: 10s
    restart: unless-stopped

  gcs:
    build: .
    command:
      - gcs
      - --api
      - 0.0.0.0:8000
      - --vehicle
      - udpout:sitl:14561-14563
      - --zenoh-connect
      - tcp/zenoh:7447
      - --data-dir
      - /data/runs
      - --home=-35.363261,149.16523,584
    environment:
      SWARM_API_TOKEN: ${SWARM_API_TOKEN:?set SWARM_API_TOKEN to a secret of 16+ characters}
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - runs:/data
    depends_on:
      sitl:
        condition: service_healthy
      zenoh:
        condition: service_started
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 15s
    restart: unless-stopped

volumes:
  runs:
