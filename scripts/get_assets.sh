#!/usr/bin/env bash
# Fetches the public mesh collections the realistic world is made of and imports them into an asset library
# (issue 15). Needs the internet (apt + git + pip) once; the generator then reads only the library folder.
#   bash scripts/get_assets.sh [LIBRARY_DIR] [VERSION]   (default: assets/ and version 1; both git-ignored)
# VERSION 1 (default) is the library the shipped default model was trained on (scripts/default_model.sh);
# VERSION 2 adds more household items of the same catalogue, pybullet_data's and robosuite's objects;
# VERSION 3 adds the YCB objects' textured Google 16k scans (elpis-lab/YCB_Dataset), 13 more catalogue items
# and 3 more pybullet_data objects; VERSION 4 adds the OCRTOC challenge's scanned household objects
# (ChenEating716/pybullet-URDF-models); VERSION 5 is version 4 with a real mass of their kind for the Sweet
# Home 3D items whose catalogue gives none (versions 1-4: 250 kg/m^3 of the bounding box). Each version keeps
# every record and file of the one before (version 5: all but those masses).
# Sources and licences: docs/formats.md, "Asset libraries".
# GIT_BASE (default https://github.com) prefixes the repositories' owner/name: a URL to clone from, or a local
# folder of mirrors (DIR/owner/name, a git directory or a work tree), whose files at the recorded commit are
# read out with scripts/git_export.py (snapshots lacking some blobs are fine: flat colours replace them).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-assets}"
VERSION="${2:-1}"
SRC="${ASSET_SOURCES:-.asset_sources}"
L=".venv/bin/lgdkit"
GIT_BASE="${GIT_BASE:-https://github.com}"
# repo OWNER/NAME COMMIT DEST: the repository's files at COMMIT in DEST
repo() {
    if [ -d "$GIT_BASE/$1" ]; then
        .venv/bin/python scripts/git_export.py "$GIT_BASE/$1" "$2" "$3"
    else
        git clone -q "$GIT_BASE/$1" "$3"
        git -C "$3" checkout -q "$2"
    fi
}
case "$VERSION" in 1|2|3|4|5) ;; *) echo "get_assets.sh: VERSION must be 1, 2, 3, 4 or 5, not '$VERSION'" >&2; exit 2;; esac
mkdir -p "$SRC"
# 1. Debian's sweethome3d-furniture (1.8-1): 820 OBJ models in .sh3f catalogues, CC0 and CC-BY 3.0.
if [ ! -d "$SRC/sweethome3d" ]; then
    (cd "$SRC" && apt-get download sweethome3d-furniture)
    dpkg-deb -x "$SRC"/sweethome3d-furniture_*_all.deb "$SRC/sweethome3d"
fi
# 2. YCB objects for pybullet: github.com/eleramp/pybullet-object-models at commit 57cc400 (the snapshot the
#    default model's library was built from; its large texture images may be absent: flat colours replace them).
if [ ! -d "$SRC/pybullet-object-models" ]; then
    repo eleramp/pybullet-object-models 57cc400 "$SRC/pybullet-object-models"
fi
EXTRA=()
if [ "$VERSION" -ge 2 ]; then
    # 3. robosuite 1.5.2's object meshes and textures (MIT), from its PyPI wheel (not installed).
    if [ ! -d "$SRC/robosuite" ]; then
        .venv/bin/python -m pip download -q --no-deps robosuite==1.5.2 -d "$SRC"
        .venv/bin/python -m zipfile -e "$SRC"/robosuite-1.5.2-py3-none-any.whl "$SRC/robosuite"
    fi
    # 4. pybullet_data: ships with the pybullet wheel already installed in .venv (zlib licence).
    EXTRA=(--library-version "$VERSION" --robosuite "$SRC/robosuite"
           --pybullet-data "$(.venv/bin/python -c 'import pybullet_data; print(pybullet_data.getDataPath())')")
    if [ "$VERSION" -ge 3 ]; then
        # 5. YCB Google 16k scans with textures and CoACD convex parts: github.com/elpis-lab/YCB_Dataset at
        #    commit b7d8884 (repository MIT; the YCB meshes CC-BY 4.0). About 150 MB.
        if [ ! -d "$SRC/YCB_Dataset" ]; then
            repo elpis-lab/YCB_Dataset b7d8884aff05a801df77486fbc87ebdc7716b309 "$SRC/YCB_Dataset"
        fi
        EXTRA+=(--ycb16k "$SRC/YCB_Dataset/ycb")
    fi
    if [ "$VERSION" -ge 4 ]; then
        # 6. OCRTOC's scanned objects (ocrtoc_materials, BSD; the YCB ones CC-BY 4.0) for pybullet:
        #    github.com/ChenEating716/pybullet-URDF-models at commit 6428163 (repository MIT). About 300 MB; its
        #    largest texture images are absent from some snapshots (flat colours replace them).
        if [ ! -d "$SRC/pybullet-URDF-models" ]; then
            repo ChenEating716/pybullet-URDF-models 64281636cc8293180280023d2ff8d49daaeac1c6 "$SRC/pybullet-URDF-models"
        fi
        EXTRA+=(--ocrtoc "$SRC/pybullet-URDF-models/urdf_models/models")
    fi
    # The previous version's library beside it lends its V-HACD parts to the identical meshes (REUSE=DIR to
    # name another): assets for version 2, assets_v2 for version 3, assets_v3 for version 4, assets_v4 for 5.
    DEFAULT_REUSE=assets
    [ "$VERSION" = 3 ] && DEFAULT_REUSE=assets_v2
    [ "$VERSION" = 4 ] && DEFAULT_REUSE=assets_v3
    [ "$VERSION" = 5 ] && DEFAULT_REUSE=assets_v4
    REUSE="${REUSE:-$DEFAULT_REUSE}"
    if [ -f "$REUSE/assets.json" ] && [ "$(realpath "$REUSE")" != "$(realpath -m "$OUT")" ]; then
        EXTRA+=(--reuse-collisions "$REUSE")
    fi
fi
$L data assets build "$OUT" --sweethome3d "$SRC/sweethome3d/usr/share/sweethome3d/furniture" \
    --ycb "$SRC/pybullet-object-models/pybullet_object_models/ycb_objects" "${EXTRA[@]}"
$L data assets check "$OUT"
