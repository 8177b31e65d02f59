#!/usr/bin/env bash
# Downloads and unpacks (without installing) the Debian packages that
# tools/real_collection.py converts, plus the photos tools/blender_crops.py
# uses as test backgrounds (plasma-workspace-wallpapers) and the different
# photos training crops get (mate-backgrounds: never in a test crop). Idempotent; nothing here is committed.
#
#   bash tools/real-packages.sh DIR        → DIR/debs/*.deb, DIR/pkgs/<package>/usr/...
#
# Only these packages are fetched; the furniture package reserved for an
# independent evaluation (README, "Real test protocol") is not among them (the
# sweethome3d package's own jar holds the catalogue real_collection.py reads).
set -euo pipefail
DIR="${1:?usage: real-packages.sh DIR}"
# Protocol v1's five model packages, then v2's (2026-12-18; 0ad-data is 1.4 GB,
# redeclipse-data 0.9 GB, supertuxkart-data 0.6 GB: ~3 GB in all, 8 GB unpacked).
PKGS=(sweethome3d minetest-mod-homedecor torcs-data crrcsim-data gl-117-data
      sumo-tools trigger-rally-data redeclipse-data 0ad-data supertuxkart-data inventor-data
      plasma-workspace-wallpapers mate-backgrounds)
mkdir -p "$DIR/debs" "$DIR/pkgs"
cd "$DIR/debs"
for p in "${PKGS[@]}"; do
  ls "${p}"_*.deb >/dev/null 2>&1 || apt-get download "$p"
  if [ ! -d "../pkgs/$p/usr" ]; then
    rm -rf "../pkgs/$p.tmp" && mkdir -p "../pkgs/$p.tmp"
    dpkg-deb -x "${p}"_*.deb "../pkgs/$p.tmp" && mv "../pkgs/$p.tmp" "../pkgs/$p"
  fi
done
echo "packages unpacked in $DIR/pkgs"
