#!/usr/bin/env bash
# Fetch the OSQP 0.6.3 C sources (inside the osqp==0.6.7.post3 source distribution on PyPI),
# verify the tarball's sha256 against cmake/osqp_sources.sha256, and unpack into third_party/.
# Usage: scripts/fetch_osqp.sh PYTHON   (a Python whose pip has setuptools, setuptools_scm, wheel)
set -euo pipefail
python=${1:-python3}
root=$(cd "$(dirname "$0")/.." && pwd)
dest="$root/third_party"
tarball="osqp-0.6.7.post3.tar.gz"
marker="$dest/osqp-0.6.7.post3/osqp_sources/src/osqp.c"
[ -f "$marker" ] && exit 0
mkdir -p "$dest"
if [ ! -f "$dest/$tarball" ]; then
  echo "fetching OSQP C sources ($tarball) with pip download ..."
  "$python" -m pip download --quiet --no-deps --no-build-isolation --no-binary :all: \
    osqp==0.6.7.post3 -d "$dest"
fi
(cd "$dest" && sha256sum --check --quiet "$root/cmake/osqp_sources.sha256") || {
  echo "error: $dest/$tarball does not match cmake/osqp_sources.sha256; delete it and retry" >&2
  exit 1
}
tar -xzf "$dest/$tarball" -C "$dest"
[ -f "$marker" ] || { echo "error: $marker missing after unpacking" >&2; exit 1; }
echo "OSQP sources ready in $dest/osqp-0.6.7.post3/osqp_sources"
