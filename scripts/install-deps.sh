#!/usr/bin/env bash
# Installs every Debian 12 package lensqc needs to build, test and run, and nothing else.
# Idempotent: packages already present are not touched; run as root.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git
  # OpenCASCADE 7.6: the visualisation and OCAF dev packages are needed for its CMake config.
  libocct-foundation-dev libocct-modeling-data-dev libocct-modeling-algorithms-dev
  libocct-data-exchange-dev libocct-visualization-dev libocct-ocaf-dev
  libeigen3-dev libcgal-dev libopencv-dev libnlopt-dev libnlopt-cxx-dev
  nlohmann-json3-dev libnanoflann-dev libsqlite3-dev libssl-dev
  libpq-dev  # the history in a PostgreSQL database (--db postgresql://...)
  libpng-dev  # report PNGs (OpenCV draws them; its imgcodecs is not linked)
  # Headless OpenGL: libepoxy over EGL; Mesa's llvmpipe where there is no GPU.
  libepoxy-dev libegl-dev libegl-mesa0 libgl1-mesa-dri
  libgtest-dev googletest
  chromium  # headless check of the batch index.html and trend.html (tests/batch, tests/trend)
  python3  # the independent capability computation of tests/trend
  postgresql-15  # a throwaway server for the many-stations test (tests/batch/stations_test.sh)
  sqlite3  # the same test counts the rows of an SQLite history
  poppler-utils  # pdfimages and pdftotext read report.pdf's image and text back independently of lensqc (tests)
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
if [ "$(id -u)" -ne 0 ]; then
  echo "install-deps: must run as root to install packages" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}"
