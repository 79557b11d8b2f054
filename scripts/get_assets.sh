#!/usr/bin/env bash
# Fetches the public mesh collections the realistic world is made of and imports them into an asset library
# (issue 15). Needs the internet (apt + git) once; the generator then reads only the library folder.
#   bash scripts/get_assets.sh [LIBRARY_DIR]     (default: assets/, next to data/; both are git-ignored)
# Sources and licences: docs/formats.md, "Asset libraries".
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-assets}"
SRC="${ASSET_SOURCES:-.asset_sources}"
L=".venv/bin/lgdkit"
mkdir -p "$SRC"
# 1. Debian's sweethome3d-furniture (1.8-1): 820 OBJ models in .sh3f catalogues, CC0 and CC-BY 3.0.
if [ ! -d "$SRC/sweethome3d" ]; then
    (cd "$SRC" && apt-get download sweethome3d-furniture)
    dpkg-deb -x "$SRC"/sweethome3d-furniture_*_all.deb "$SRC/sweethome3d"
fi
# 2. YCB objects for pybullet: github.com/eleramp/pybullet-object-models at commit 57cc400 (the snapshot the
#    default model's library was built from; its large texture images may be absent: flat colours replace them).
if [ ! -d "$SRC/pybullet-object-models" ]; then
    git clone -q https://github.com/eleramp/pybullet-object-models "$SRC/pybullet-object-models"
    git -C "$SRC/pybullet-object-models" checkout -q 57cc400
fi
$L data assets build "$OUT" --sweethome3d "$SRC/sweethome3d/usr/share/sweethome3d/furniture" \
    --ycb "$SRC/pybullet-object-models/pybullet_object_models/ycb_objects"
$L data assets check "$OUT"
