# One image for the studio server (`avstudio serve`) and the trainer service
# (`avstudio trainer-service`); docker-compose.yml runs it twice next to a Zenoh router.
#   docker build -t avstudio .
# The code stays in /app (an editable install), so the server finds webui/ and the trainer
# service finds configs/ next to the packages, as in a checkout.

# The web UI's browser modules (three.js, iwer), exactly as webui/package-lock.json says.
FROM node:22-slim AS webui
WORKDIR /app/webui
COPY webui/package.json webui/package-lock.json ./
RUN npm ci --no-audit --no-fund

FROM python:3.11-slim
# open3d loads libusb (and OpenMP); MuJoCo and torch need nothing else without rendering.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
# Dependencies first (a layer that survives code changes); CPU wheels of torch.
COPY pyproject.toml README.md ./
RUN mkdir -p twin demos_store trainer server \
    && touch twin/__init__.py demos_store/__init__.py trainer/__init__.py server/__init__.py \
    && pip install --extra-index-url https://download.pytorch.org/whl/cpu -e . \
    && rm -rf twin demos_store trainer server
COPY twin ./twin
COPY demos_store ./demos_store
COPY trainer ./trainer
COPY server ./server
COPY configs ./configs
COPY webui ./webui
COPY --from=webui /app/webui/node_modules ./webui/node_modules
RUN useradd --create-home --uid 1000 avstudio \
    && mkdir -p /data/studio/credentials /data/trainer /credentials \
    && chown -R avstudio:avstudio /data /credentials \
    && chmod 700 /data/studio/credentials /credentials
USER avstudio
# Client-mode Zenoh behind a router by default (docker-compose.yml names it `zenoh`).
ENV AVSTUDIO_ZENOH_MODE=client \
    AVSTUDIO_ZENOH_CONNECT=tcp/zenoh:7447 \
    AVSTUDIO_ZENOH_LISTEN="" \
    AVSTUDIO_DATA=/data/studio \
    AVSTUDIO_TRAINER_DATA=/data/trainer \
    AVSTUDIO_CONFIGS=/app/configs
VOLUME ["/data"]
EXPOSE 8000
ENTRYPOINT ["avstudio"]
CMD ["--help"]
