#!/usr/bin/env bash
# build.sh [--base IMAGE]: the wallsim image (wallsim:latest), built without any network
# inside the build.
#
#   1. the base: docker/base.sh's locally made Debian image (made once per machine), or
#      IMAGE with --base (python:3.11-slim where Docker Hub can be reached);
#   2. the wheelhouse, docker/wheelhouse/: wallsim's own wheel (pip wheel of the project,
#      under wallsim/) and every dependency's (pip download, under deps/), for the image's
#      Python (CPython 3.11, glibc 2.36, this machine's architecture) whatever Python or OS
#      runs this script. The dependencies are downloaded again only when pyproject.toml
#      changes; the project's wheel is made every time (reproducibly: an unchanged source
#      makes the same file, so Docker's layer cache holds);
#   3. docker build -f docker/Dockerfile, which installs from the wheelhouse with
#      pip install --no-index.
#
# PYTHON (default: the repository's .venv, else python3) runs pip on the host. Prints the
# times of the steps.
set -euo pipefail

ROOT=$(cd -- "$(dirname -- "$0")/.." && pwd)
WHEELHOUSE=$ROOT/docker/wheelhouse
IMAGE=${WALLSIM_IMAGE:-wallsim:latest}
# the image's Python: Debian 12's (and python:3.11-slim's) CPython 3.11 on glibc 2.36
PY_VERSION=3.11 PY_ABI=cp311 GLIBC_MINOR=36

die() { echo "build.sh: $*" >&2; exit 1; }
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }
step() {  # step WHAT: WHAT took so long
    local now
    now=$(now_ms)
    printf 'build.sh: %-40s %6.1f s\n' "$1" "$(( now - last ))e-3" >&2
    last=$now
}

base=
while [[ $# -gt 0 ]]; do
    case $1 in
        --base) base=${2:?--base needs an image}; shift 2 ;;
        *) echo "usage: $0 [--base IMAGE]" >&2; exit 2 ;;
    esac
done
if [[ -z ${PYTHON:-} ]]; then
    PYTHON=python3
    [[ -x $ROOT/.venv/bin/python ]] && PYTHON=$ROOT/.venv/bin/python
fi
"$PYTHON" -m pip --version >/dev/null 2>&1 || die "$PYTHON has no pip"
docker version --format '{{.Server.Version}}' >/dev/null 2>&1 || die "no Docker daemon answers"

last=$(now_ms)
[[ -n $base ]] || base=$("$ROOT/docker/base.sh")
step "base image $base"

case $(uname -m) in
    x86_64|amd64) arch=x86_64 ;;
    aarch64|arm64) arch=aarch64 ;;
    *) die "no manylinux wheels for $(uname -m)" ;;
esac
platforms=()
for ((minor = GLIBC_MINOR; minor >= 17; minor--)); do
    platforms+=(--platform "manylinux_2_${minor}_$arch")
done
platforms+=(--platform "manylinux2014_$arch")
[[ $arch == x86_64 ]] && platforms+=(--platform manylinux2010_x86_64 --platform manylinux1_x86_64)

# the project's wheel: pure Python; SOURCE_DATE_EPOCH fixes the timestamps in the zip
mkdir -p "$WHEELHOUSE/wallsim" "$WHEELHOUSE/deps"
fresh=$(mktemp -d)
trap 'rm -rf -- "$fresh"' EXIT
SOURCE_DATE_EPOCH=315532800 "$PYTHON" -m pip wheel --quiet --no-deps --wheel-dir "$fresh" \
    "$ROOT" >&2
wheel=$(cd "$fresh" && ls wallsim-*.whl)
if ! cmp -s "$fresh/$wheel" "$WHEELHOUSE/wallsim/$wheel"; then
    rm -f "$WHEELHOUSE"/wallsim/*.whl
    mv "$fresh/$wheel" "$WHEELHOUSE/wallsim/"
fi
step "wheel $wheel"

# the dependencies, as the wheel's metadata names them, for the image's platform
stamp=$( { cat "$ROOT/pyproject.toml"; echo "$PY_ABI ${platforms[*]}"; } | sha256sum | cut -c1-16)
if [[ $(cat "$WHEELHOUSE/deps/.stamp" 2>/dev/null) != "$stamp" ]]; then
    rm -f "$WHEELHOUSE"/deps/*.whl "$WHEELHOUSE/deps/.stamp"
    "$PYTHON" -m pip download --quiet --dest "$WHEELHOUSE/deps" --only-binary=:all: \
        --python-version "$PY_VERSION" --implementation cp --abi "$PY_ABI" --abi abi3 \
        --abi none "${platforms[@]}" "$WHEELHOUSE/wallsim/$wheel" >&2
    rm -f "$WHEELHOUSE/deps/$wheel"   # pip download copies the requirement itself too
    echo "$stamp" >"$WHEELHOUSE/deps/.stamp"
fi
step "dependencies: $(ls "$WHEELHOUSE"/deps/*.whl | wc -l) wheels"

log=$fresh/build.log
if ! docker build --force-rm --file "$ROOT/docker/Dockerfile" --build-arg "BASE=$base" \
        --tag "$IMAGE" "$ROOT" >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    die "docker build failed (its output above)"
fi
step "docker build $IMAGE"
echo "$IMAGE"
