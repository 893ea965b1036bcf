# swarm-gcs: one image for every service of docker-compose.yml (sitl, gcs, agents).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    MAVLINK20=1

WORKDIR /app
COPY pyproject.toml README.md constraints.txt ./
COPY swarm_core ./swarm_core
COPY swarm_mavlink ./swarm_mavlink
COPY sitl_quad ./sitl_quad
COPY flightlog ./flightlog
COPY gcs ./gcs
COPY scenarios ./scenarios
COPY drills ./drills
COPY swarm_cli ./swarm_cli
COPY api ./api
RUN pip install --no-cache-dir -c constraints.txt . \
    && python -c "import sitl_quad._kernels"

# The API (gcs service) and the vehicles' UDP ports (sitl service).
EXPOSE 8000 14561-14563/udp
ENTRYPOINT ["swarm"]
CMD ["--help"]
