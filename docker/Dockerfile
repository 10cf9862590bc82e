# wallsim: one image for the router, the server, the robots and the viewer.
#   docker/build.sh                       here: a local Debian base and a wheelhouse, no network
#   docker build -f docker/Dockerfile -t wallsim .    where PyPI and Docker Hub can be reached
#   docker run --rm wallsim server --help
# BASE must have CPython 3.11 with venv (docker/base.sh's Debian 12, or python:3.11-slim).
ARG BASE=python:3.11-slim

FROM ${BASE} AS install
# docker/build.sh fills docker/wheelhouse/ with every wheel wallsim needs (deps/, then
# wallsim/, so that a code change reinstalls only wallsim): installed with --no-index.
COPY docker/wheelhouse/deps/ /wheelhouse/deps/
RUN python3 -m venv /opt/wallsim \
 && if ls /wheelhouse/deps/*.whl >/dev/null 2>&1; then \
        /opt/wallsim/bin/pip install --quiet --no-index --no-cache-dir /wheelhouse/deps/*.whl; \
    fi
COPY docker/wheelhouse/wallsim/ /wheelhouse/wallsim/
RUN if ls /wheelhouse/wallsim/*.whl >/dev/null 2>&1; then \
        /opt/wallsim/bin/pip install --quiet --no-index --no-cache-dir --no-deps \
            /wheelhouse/wallsim/*.whl; \
    fi
# Without a wheelhouse (a plain `docker compose build`), pip builds and fetches everything.
COPY . /src/
RUN [ -x /opt/wallsim/bin/wallsim ] \
 || /opt/wallsim/bin/pip install --quiet --no-cache-dir --disable-pip-version-check /src

FROM ${BASE}
RUN useradd --create-home --uid 10001 wallsim
COPY --from=install /opt/wallsim /opt/wallsim
WORKDIR /app
COPY maps ./maps
ENV PATH=/opt/wallsim/bin:$PATH \
    PYTHONUNBUFFERED=1
USER wallsim
EXPOSE 7447 8000
ENTRYPOINT ["wallsim"]
CMD ["--help"]
