#!/usr/bin/env bash
# Installs the Debian 12 packages endocp needs to build, test and analyse, and only
# those that are missing. Does nothing (and needs no root) when all are present.
set -euo pipefail
packages=(
  build-essential cmake pkg-config git
  libtbb-dev libeigen3-dev coinor-libipopt-dev libhdf5-dev hdf5-tools libdeflate-dev
  libcli11-dev libfmt-dev libtomlplusplus-dev libgtest-dev libgmock-dev libbenchmark-dev libboost-math-dev
  nlohmann-json3-dev
  python3-h5py python3-numpy python3-matplotlib
  python3-dev pybind11-dev python3-pytest
  python3-xarray python3-h5netcdf python3-pandas python3-pil
  libopenmpi-dev openmpi-bin
  help2man bash-completion
)
missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
