# The secure profile of the demo: mutual TLS, passwords and access control (README.md here).
#   WALLSIM_SECURE_DIR=/secure docker/secure/make-certs.sh docker/secure/out
#   export WALLSIM_UID=$(id -u) WALLSIM_GID=$(id -g)
#   docker compose -f docker/compose.yaml -f docker/secure/compose.secure.yaml up
# (with zenohd as the router: -f docker/compose.zenohd.yaml before this file).
# Relative paths are relative to docker/ (the first compose file's folder); WALLSIM_SECURE_OUT
# names another folder of make-certs.sh's files (an absolute path).
# The access control is per robot id, so the robots are robot1 and robot2: no --scale here.

x-secure: &secure
  volumes: ["${WALLSIM_SECURE_OUT:-./secure/out}:/secure:ro"]
  # the keys are mode 600 and belong to whoever made them: run as that user
  user: "${WALLSIM_UID:-10001}:${WALLSIM_GID:-10001}"

x-secure-wallsim: &secure-wallsim
  <<: *secure
  environment:
    RUST_LOG: "warn"
    NUMBA_CACHE_DIR: /tmp/numba  # writable for any user

services:
  router:
    <<: *secure
    # zenohd's arguments (wallsim router's, or zenohd's with compose.zenohd.yaml); the
    # config listens on tls/0.0.0.0:7447, multicast scouting off
    command: ["-c", "/secure/router.json5"]

  server:
    <<: *secure-wallsim
    command: ["server", "--map", "maps/dd.yaml", "-c", "/secure/server.json5"]

  robot-left:
    <<: *secure-wallsim
    command: ["robot", "--id", "robot1", "-c", "/secure/robot1.json5",
              "--x-range", "3.0", "4.75", "--y-range", "7.0", "17.0"]

  robot-right:
    <<: *secure-wallsim
    command: ["robot", "--id", "robot2", "-c", "/secure/robot2.json5",
              "--x-range", "8.5", "11.0", "--y-range", "10.0", "14.0"]

  viewer:
    <<: *secure-wallsim
    # read-only here: the page's spawn and delete buttons are refused by the router
    command: ["view", "-c", "/secure/viewer.json5", "--http", "0.0.0.0:8000"]
