# The whole demo: docker compose -f docker/compose.yaml up
# then open http://127.0.0.1:8000/ ; more robots: --scale robot-left=3
# Zenoh needs no multicast here: every part connects to the router by its service name.
# The router is `wallsim router` from the same image; where Docker Hub can be reached,
#   docker compose -f docker/compose.yaml -f docker/compose.zenohd.yaml up
# runs the official zenohd image instead, with the same arguments.
#
# Every service is on the demo's own network and nothing else; the only port published is
# the viewer's, on 127.0.0.1. Settings (the defaults suit a single demo):
#   WALLSIM_VIEWER_PORT  the viewer's port on 127.0.0.1               (8000)
#   WALLSIM_SUBNET       the demo network's IPv4 subnet                (10.78.0.0/24)
#   WALLSIM_BRIDGE       its Linux bridge's name (wsdemo*, see docker/dockerd.sh)  (wsdemo0)
#   WALLSIM_BASE         the image's base, built with CPython 3.11      (python:3.11-slim;
#                        docker/build.sh builds from a local Debian base instead)

x-wallsim: &wallsim
  image: wallsim:latest
  restart: unless-stopped
  init: true   # a PID 1 that forwards SIGTERM: `down` stops the parts at once
  environment:
    RUST_LOG: "warn"
  networks: [demo]

# the services that build wallsim:latest (the router does not: compose.zenohd.yaml swaps
# its image); `docker-compose` 1.x wants `docker-compose build` before the first `up`
x-wallsim-built: &wallsim-built
  <<: *wallsim
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE: ${WALLSIM_BASE:-python:3.11-slim}

services:
  # zenohd's arguments: compose.zenohd.yaml swaps the image and the entrypoint, no more
  router:
    <<: *wallsim
    entrypoint: ["wallsim", "router"]
    command: ["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]

  server:
    <<: *wallsim-built
    command: ["server", "--map", "maps/dd.yaml", "-m", "client", "-e", "tcp/router:7447",
              "--no-multicast-scouting"]
    depends_on: [router]

  # Robot ids come from the server (robot0, robot1, ...), so --scale works.
  robot-left:
    <<: *wallsim-built
    command: ["robot", "-e", "tcp/router:7447", "--no-multicast-scouting",
              "--x-range", "3.0", "4.75", "--y-range", "7.0", "17.0"]
    depends_on: [server]

  robot-right:
    <<: *wallsim-built
    command: ["robot", "-e", "tcp/router:7447", "--no-multicast-scouting",
              "--x-range", "8.5", "11.0", "--y-range", "10.0", "14.0"]
    depends_on: [server]

  viewer:
    <<: *wallsim-built
    command: ["view", "-e", "tcp/router:7447", "--no-multicast-scouting",
              "--http", "0.0.0.0:8000"]
    ports: ["127.0.0.1:${WALLSIM_VIEWER_PORT:-8000}:8000"]
    depends_on: [router]

networks:
  demo:
    driver: bridge
    driver_opts:
      com.docker.network.bridge.name: ${WALLSIM_BRIDGE:-wsdemo0}
    ipam:
      config:
        - subnet: ${WALLSIM_SUBNET:-10.78.0.0/24}
