# The whole demo: docker compose -f docker/compose.yaml up
# then open http://localhost:8000/ ; more robots: --scale robot-left=3
# Zenoh needs no multicast here: every part connects to the router by its service name.
name: wallsim

x-wallsim: &wallsim
  image: wallsim:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: unless-stopped
  environment:
    RUST_LOG: "warn"

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    restart: unless-stopped

  server:
    <<: *wallsim
    command: ["server", "--map", "maps/dd.yaml", "-m", "client", "-e", "tcp/router:7447",
              "--no-multicast-scouting"]
    depends_on: [router]

  # Robot ids come from the server (robot0, robot1, ...), so --scale works.
  robot-left:
    <<: *wallsim
    command: ["robot", "-e", "tcp/router:7447", "--no-multicast-scouting",
              "--x-range", "3.0", "4.75", "--y-range", "7.0", "17.0"]
    depends_on: [server]

  robot-right:
    <<: *wallsim
    command: ["robot", "-e", "tcp/router:7447", "--no-multicast-scouting",
              "--x-range", "8.5", "11.0", "--y-range", "10.0", "14.0"]
    depends_on: [server]

  viewer:
    <<: *wallsim
    command: ["view", "-e", "tcp/router:7447", "--no-multicast-scouting",
              "--http", "0.0.0.0:8000"]
    ports: ["8000:8000"]
    depends_on: [router]
