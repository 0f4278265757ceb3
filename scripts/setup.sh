#!/usr/bin/env bash
# Installs the Debian packages LDE builds and runs with, plus any named as arguments (the fuzz build's
# clang, the opt-in Slurm test's daemons). Idempotent: when every package is already installed it
# only checks (dpkg-query) and returns in well under a second.
#   scripts/setup.sh [EXTRA_PACKAGE...]
set -euo pipefail

packages=(
  build-essential cmake ninja-build ccache pkg-config git
  libtorch-dev            # LibTorch 1.13 (CPU): tensors, autograd, optimisers (nn, adapt)
  libgloo-dev             # Gloo headers for c10d's ProcessGroupGloo: data-parallel training
                          #   (LibTorch links the same libgloo0 snapshot; optional at build time)
  libopenblas0-pthread    # without it Debian's LibTorch uses the reference BLAS (~4x slower)
  libgoogle-glog-dev      # LibTorch logs through glog; lde_nn sinks it into lde::log() (torch_log.cpp)
  libeigen3-dev           # geometry
  libembree-dev           # Embree 3 ray casting (sim)
  libyaml-cpp-dev         # configs, native dataset index
  nlohmann-json3-dev      # detections JSON, dataset files
  libcli11-dev            # the lde command line
  libspdlog-dev libfmt-dev
  libcairo2-dev           # BEV pictures and plots (viz)
  liblzf-dev              # PCD binary_compressed (LZF)
  zlib1g-dev              # CRC-32 of the feature packets (comm)
  libgtest-dev libgmock-dev libbenchmark-dev
)
packages+=("$@")

missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done

if ((${#missing[@]} == 0)); then
  exit 0
fi

echo "setup: installing ${#missing[@]} Debian package(s): ${missing[*]}" >&2
sudo_cmd=()
if [[ $(id -u) -ne 0 ]]; then sudo_cmd=(sudo); fi
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -qq
"${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "setup: done" >&2
