#!/usr/bin/env bash
# Installs the real model collections and the software GPU driver the test
# suite uses (Debian 12). Idempotent. Nothing here is committed to the repo.
#
#   assimp-testmodels  /usr/share/assimp/models      odd OBJ/glTF/GLB files
#   assimp-utils       `assimp export`                AC3D → GLB for glTF tests
#   mesa-vulkan-drivers + libvulkan1                  lavapipe (wgpu on CPU)
#   pybullet 3.2.7 wheel → $VIEWDEX_DATA/pybullet_data (1000 real OBJ meshes)
set -euo pipefail

DATA="${VIEWDEX_DATA:-/var/tmp/viewdex-data}"
mkdir -p "$DATA"

if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
need=()
for p in assimp-testmodels assimp-utils mesa-vulkan-drivers libvulkan1 unzip; do
  dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

if [ ! -f "$DATA/pybullet_data/random_urdfs/000/000.obj" ]; then
  tmp="$(mktemp -d)"
  python3 -m pip download --quiet --no-deps --dest "$tmp" pybullet==3.2.7
  unzip -q -o "$tmp"/pybullet-3.2.7-*.whl 'pybullet_data/*' -d "$DATA"
  rm -rf "$tmp"
fi
echo "test data ready in $DATA"
