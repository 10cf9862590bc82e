# The router from the official Zenoh image (zenohd) instead of `wallsim router`, where it
# can be pulled:
#   docker compose -f docker/compose.yaml -f docker/compose.zenohd.yaml up
# and with the secure profile, this file before docker/secure/compose.secure.yaml.
# The arguments are compose.yaml's (zenohd's flags are `wallsim router`'s): only the image
# and its own entrypoint change. Keep the version with the eclipse-zenoh Python package's.
services:
  router:
    image: eclipse/zenoh:1.10.2
    entrypoint: ["/entrypoint.sh"]   # the image's: exec /zenohd "$@"
