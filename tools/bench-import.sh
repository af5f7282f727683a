#!/usr/bin/env bash
# The import at survey scale: `synth --export metashape` renders a 64 × 64 reef (4096 turned
# images of 940 px, a 20 000 × 20 000 px orthomosaic), then `import metashape` rebuilds
# the site from its camera XML, GeoTIFF mosaic and DEM and TagLab project. Prints each
# step's wall time and peak RSS (GNU time) and the import's own phase timings.
# Usage: tools/bench-import.sh [WORKDIR] (default: a fresh temporary folder).
set -euo pipefail
B=${REEFSCOUT:-target/release/reefscout}
W=${1:-$(mktemp -d)}
mkdir -p "$W"
grep -m1 -o 'model name.*' /proc/cpuinfo || true
echo "cpu flags: $(grep -m1 flags /proc/cpuinfo | tr ' ' '\n' | grep -E '^(avx2|fma|avx512f|avx512_bf16|amx_bf16)$' | tr '\n' ' ')"
measure() {
    local what=$1; shift
    /usr/bin/time -f "$what: %e s wall, %M KiB peak RSS" "$@"
}
measure synth "$B" synth --site sparse --grid 64 --site-m 80 --image-px 940 --headings varied \
    --export metashape --out "$W/site"
M="$W/site/metashape"
ls -l "$M"
measure import "$B" import metashape --cameras "$M/cameras.xml" --images "$W/site/images" \
    --ortho "$M/ortho.tif" --dem "$M/dem.tif" --taglab "$M/taglab.json" \
    --species gorgonia,orbicella,antillogorgia --out "$W/imported"
measure "site check" "$B" site check "$W/imported" | head -3
