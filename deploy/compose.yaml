# deploy/compose.yaml — the server side in containers: zenohd with the RocksDB
# map storage, and (profile "store") the embedded SQLite store instead.
# Not run in this project's CI (no container engine there): a test checks that it
# parses and names what it needs. Build the images from the repository root:
#   docker compose -f deploy/compose.yaml up -d            # zenohd + RocksDB
#   docker compose -f deploy/compose.yaml --profile store up -d dtem-store
# zenohd and its plugins come from tools/build-zenohd: copy the directory it
# prints to deploy/zenohd/ before building (the image only copies files in).
name: dtem-server

services:
  zenohd:
    image: dtem/zenohd:1.10.2
    build:
      context: ..
      dockerfile_inline: |
        FROM debian:bookworm-slim
        RUN useradd --system --home /var/lib/dtem dtem && mkdir -p /var/lib/dtem /etc/dtem \
            && chown dtem /var/lib/dtem
        COPY deploy/zenohd/zenohd deploy/zenohd/libzenoh_plugin_storage_manager.so \
             deploy/zenohd/libzenoh_backend_rocksdb.so /opt/dtem/zenohd/
        COPY router_config/server.json5 router_config/server-tls.json5 /etc/dtem/
        USER dtem
        ENTRYPOINT ["/opt/dtem/zenohd/zenohd"]
    command: ["-c", "/etc/dtem/server.json5", "--listen", "tcp/0.0.0.0:7447"]
    env_file: dtem.env
    environment:
      ZENOH_BACKEND_ROCKSDB_ROOT: /var/lib/dtem/rocksdb
    ports:
      - "7447:7447/tcp"
    volumes:
      - rocksdb:/var/lib/dtem
      # the users file (user:password lines), kept out of the image
      - /etc/dtem/zenoh-users.txt:/etc/dtem/zenoh-users.txt:ro
    restart: unless-stopped
    stop_grace_period: 30s

  dtem-store:
    profiles: ["store"]
    image: dtem/dtem:0.1.0
    build:
      context: ..
      dockerfile_inline: |
        FROM python:3.11-slim
        COPY . /src
        RUN pip install --no-cache-dir '/src[mesh]' && useradd --system dtem \
            && mkdir -p /var/lib/dtem && chown dtem /var/lib/dtem
        USER dtem
        ENTRYPOINT ["dtem"]
    command: ["-v", "store", "--mesh", "${DTEM_MESH:-lab}", "--db", "/var/lib/dtem/maps.db",
              "--config", "/etc/dtem/store.json5"]
    env_file: dtem.env
    volumes:
      - sqlite:/var/lib/dtem
      - /etc/dtem/robot.json5:/etc/dtem/store.json5:ro
    restart: unless-stopped
    stop_grace_period: 30s

volumes:
  rocksdb:
  sqlite:
