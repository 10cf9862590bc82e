#!/usr/bin/env bash
# base.sh: the wallsim image's base, made here instead of pulled: a minimal Debian root
# filesystem with Python (python3, python3-venv, python3-pip), made by mmdebstrap from the
# Debian archive this machine's apt uses, and imported with `docker import`.
#
# Prints the image's name, wallsim-base:<hash>. The hash is this script's own content (the
# package list, the options) and the Debian release and architecture: the base is made
# once per machine, and again only when one of those changes. It is also tagged
# wallsim-base:latest.
#
# The suite is the host's own Debian release (bookworm here: its python3 is CPython 3.11,
# which is what docker/build.sh downloads wheels for), and the archive is the one the
# host's apt sources name for it (its main, -updates and -security suites). Needs root,
# mmdebstrap (apt-get install mmdebstrap) and a running Docker daemon.
set -euo pipefail

# libstdc++6: manylinux wheels (numpy, numba, shapely...) expect the system's, as PEP 600
# allows; passwd: useradd, for the image's user
PACKAGES=python3,python3-venv,python3-pip,libstdc++6,passwd
HERE=$(cd -- "$(dirname -- "$0")" && pwd)

die() { echo "base.sh: $*" >&2; exit 1; }

. /etc/os-release
[[ ${ID:-} == debian && -n ${VERSION_CODENAME:-} ]] ||
    die "this host is not Debian (${PRETTY_NAME:-unknown}): make the base elsewhere, or build FROM python:3.11-slim (docs/deployment.md)"
SUITE=$VERSION_CODENAME
ARCH=$(dpkg --print-architecture)

hash=$( { cat "$HERE/base.sh"; echo "$SUITE $ARCH"; } | sha256sum | cut -c1-12)
IMAGE=wallsim-base:$hash

if docker image inspect "$IMAGE" >/dev/null 2>&1; then
    docker tag "$IMAGE" wallsim-base:latest
    echo "$IMAGE"
    exit 0
fi
command -v mmdebstrap >/dev/null || die "mmdebstrap is not installed (apt-get install mmdebstrap)"

# The host's apt sources for its own release, one-line format: deb URI SUITE COMPONENTS.
# Read from sources.list and the deb822 *.sources files; other vendors' entries are left out.
sources() {
    local file
    for file in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
        [[ -f $file ]] || continue
        sed -n 's/^deb \(\[[^]]*\] \)\{0,1\}\([^ ]*\) \([^ ]*\) \(.*\)$/\2 \3 \4/p' "$file"
    done
    for file in /etc/apt/sources.list.d/*.sources; do
        [[ -f $file ]] || continue
        awk 'function flush() { if (types ~ /(^| )deb( |$)/) for (i in u) for (j in s) print u[i], s[j], comps;
                                 delete u; delete s; types = comps = "" }
             /^[ \t]*#/ { next }
             /^[ \t]*$/ { flush(); next }
             tolower($1) == "types:" { $1 = ""; types = $0 }
             tolower($1) == "uris:" { for (i = 2; i <= NF; i++) u[i] = $i }
             tolower($1) == "suites:" { for (i = 2; i <= NF; i++) s[i] = $i }
             tolower($1) == "components:" { $1 = ""; comps = substr($0, 2) }
             END { flush() }' "$file"
    done
}
mirrors=$(sources | awk -v s="$SUITE" '$2 == s || $2 == s "-updates" || $2 == s "-security" {
                                             print "deb " $1 " " $2 " main" }' | sort -u)
[[ -n $mirrors ]] || die "no apt source for Debian $SUITE in /etc/apt/sources.list*"

work=$(mktemp -d)
trap 'rm -rf -- "$work"' EXIT
echo "$mirrors" >"$work/sources.list"
echo "base.sh: making $IMAGE (Debian $SUITE $ARCH, $PACKAGES) from:" >&2
sed 's/^/    /' "$work/sources.list" >&2

# --variant=essential: dpkg and the Essential set, no apt (the image never installs .debs);
# no documentation, manual pages or translations
mmdebstrap --quiet --variant=essential --architectures="$ARCH" --include="$PACKAGES" \
    --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
    --dpkgopt='path-exclude=/usr/share/info/*' \
    "$SUITE" "$work/rootfs.tar" - <"$work/sources.list"

docker import --message "docker/base.sh: Debian $SUITE $ARCH with $PACKAGES" \
    --change 'ENV LANG=C.UTF-8' --change 'CMD ["/bin/bash"]' \
    "$work/rootfs.tar" "$IMAGE" >/dev/null
docker tag "$IMAGE" wallsim-base:latest
echo "$IMAGE"
