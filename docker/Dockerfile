# wallsim: one image for the server, the robots and the viewer.
#   docker build -f docker/Dockerfile -t wallsim .
#   docker run --rm wallsim server --help
FROM python:3.12-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN useradd --create-home --uid 10001 wallsim
WORKDIR /app

# dependencies first, so that a code change does not reinstall them
COPY pyproject.toml README.md ./
COPY common ./common
COPY server ./server
COPY robot ./robot
COPY viewer ./viewer
COPY lab ./lab
COPY maps ./maps
RUN pip install --no-compile . \
 && chown -R wallsim:wallsim /app

USER wallsim
EXPOSE 8000
ENTRYPOINT ["wallsim"]
CMD ["--help"]
