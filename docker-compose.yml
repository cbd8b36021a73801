# Multi-host deployment of AV Studio: a Zenoh router, the studio server and the trainer
# service. Server and trainer run the repo's one image (Dockerfile) as client-mode Zenoh
# sessions that connect to the router; everything is set through environment variables
# (defaults below, override in a `.env` file or the shell). See docs/closed_loop.md.
#
#   docker compose up --build         # studio on http://127.0.0.1:8000, viser on :8080
#   docker compose exec server cat /data/studio/token
#
# A robot's zenoh-bridge-ros2dds connects to the router's port 7447 as well.
x-zenoh-client: &zenoh-client
  AVSTUDIO_ZENOH_MODE: client
  AVSTUDIO_ZENOH_CONNECT: ${AVSTUDIO_ZENOH_CONNECT:-tcp/zenoh:7447}
  AVSTUDIO_ZENOH_LISTEN: ""
  AVSTUDIO_ZENOH_PREFIX: ${AVSTUDIO_ZENOH_PREFIX:-avstudio}

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    ports:
      - "${AVSTUDIO_ZENOH_PORT:-7447}:7447"   # Zenoh TCP: clients connect with tcp/<host>:7447
    environment:
      RUST_LOG: "zenoh=info"

  server:
    build: .
    image: avstudio:latest
    restart: unless-stopped
    depends_on: [zenoh]
    command:
      - serve
      - --host
      - 0.0.0.0                  # inside the container; the ports below stay on loopback
      - --api-port
      - "8000"
      - --viser-port
      - "8080"
      - --data-dir
      - /data/studio
    environment:
      <<: *zenoh-client
    ports:
      - "${AVSTUDIO_BIND:-127.0.0.1}:${AVSTUDIO_API_PORT:-8000}:8000"
      - "${AVSTUDIO_BIND:-127.0.0.1}:${AVSTUDIO_VISER_PORT:-8080}:8080"
    volumes:
      - studio-data:/data/studio

  trainer:
    build: .
    image: avstudio:latest
    restart: unless-stopped
    depends_on: [zenoh]
    command:
      - trainer-service
      - --data-dir
      - /data/trainer
      - --configs
      - /app/configs
    environment:
      <<: *zenoh-client
      AVSTUDIO_TRAINER_WORKERS: ${AVSTUDIO_TRAINER_WORKERS:-1}
      AVSTUDIO_TORCH_THREADS: ${AVSTUDIO_TORCH_THREADS:-4}
    volumes:
      - trainer-data:/data/trainer

volumes:
  studio-data:
  trainer-data:
