# Multi-host deployment of AV Studio: a Zenoh router, the studio server and the trainer
# service. Server and trainer run the repo's one image (Dockerfile) as client-mode Zenoh
# sessions that connect to the router; everything is set through environment variables
# (defaults below, override in a `.env` file or the shell). See docs/closed_loop.md.
#
#   docker compose up --build         # studio on http://127.0.0.1:8000, viser at :8000/viser/
#   docker compose exec server cat /data/studio/token
#
# The bus is authenticated: the one-shot `credentials` service makes the Zenoh logins and the
# policy signing key once in the `bus-credentials` volume (`avstudio bus credentials`); the
# router admits only those users, under the access control in router.json5; the studio finds
# them as its <data>/credentials, the trainer reads trainer.json. A robot's
# zenoh-bridge-ros2dds connects to the router's port 7447 with robot.json's user/password:
#   docker compose run --rm --entrypoint cat credentials /credentials/robot.json
x-zenoh-client: &zenoh-client
  AVSTUDIO_ZENOH_MODE: client
  AVSTUDIO_ZENOH_CONNECT: ${AVSTUDIO_ZENOH_CONNECT:-tcp/zenoh:7447}
  AVSTUDIO_ZENOH_LISTEN: ""
  AVSTUDIO_ZENOH_PREFIX: ${AVSTUDIO_ZENOH_PREFIX:-avstudio}

services:
  credentials:                 # one-shot: makes the bus credentials once, keeps them after
    build: .
    image: avstudio:latest
    command:
      - bus
      - credentials
      - --out
      - /credentials
    environment:
      AVSTUDIO_ZENOH_PREFIX: ${AVSTUDIO_ZENOH_PREFIX:-avstudio}
    volumes:
      - bus-credentials:/credentials

  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    depends_on:
      credentials:
        condition: service_completed_successfully
    command:                     # usrpwd dictionary + access control (demos_store/bus_acl.py)
      - -c
      - /credentials/router.json5
    ports:
      - "${AVSTUDIO_ZENOH_PORT:-7447}:7447"   # Zenoh TCP: clients connect with tcp/<host>:7447
    environment:
      RUST_LOG: "zenoh=info"
    volumes:
      - bus-credentials:/credentials:ro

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
      - "8080"                   # viser's internal port: 127.0.0.1 in the container, not mapped
      - --data-dir
      - /data/studio
    environment:
      <<: *zenoh-client
    ports:
      - "${AVSTUDIO_BIND:-127.0.0.1}:${AVSTUDIO_API_PORT:-8000}:8000"
    volumes:
      - studio-data:/data/studio
      - bus-credentials:/data/studio/credentials   # studio.json, policy-signing.pub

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
      AVSTUDIO_CREDENTIALS: /credentials/trainer.json
    volumes:
      - trainer-data:/data/trainer
      - bus-credentials:/credentials:ro

volumes:
  studio-data:
  trainer-data:
  bus-credentials:
