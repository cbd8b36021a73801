# Multi-host deployment of AV Studio. The Zenoh router is the bus every part connects to
# (key space `avstudio/...`, see docs). The studio server and the trainer service join it
# in client mode once their images exist (the closed-loop issue adds their Dockerfiles).
services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    ports:
      - "7447:7447"   # Zenoh TCP: clients connect with tcp/<host>:7447
    environment:
      RUST_LOG: "zenoh=info"
