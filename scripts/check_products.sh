#!/usr/bin/env bash
# External checks of the DEM products in DIR (issue 6, "Done when"):
#  (a) DIR/dem.tif opens in GDAL (rasterio): one float32 band, nodata NaN, and the pixel size
#      and origin equal those of the sibling DIR/dem.json (robust-dem/1);
#  (b) DIR/mesh.glb passes the Khronos glTF validator (npm gltf-validator) with 0 errors.
# Installs its own tools into a cache directory outside the repository (a Python venv with
# rasterio, and gltf-validator under npm --prefix); later runs reuse it.
# Usage: scripts/check_products.sh DIR        Exit status 0 only when both checks pass.
set -euo pipefail

dir=${1:?usage: check_products.sh DIR}
[ -f "$dir/dem.tif" ] || { echo "check_products: no $dir/dem.tif" >&2; exit 2; }
[ -f "$dir/dem.json" ] || { echo "check_products: no $dir/dem.json" >&2; exit 2; }
[ -f "$dir/mesh.glb" ] || { echo "check_products: no $dir/mesh.glb" >&2; exit 2; }

cache=${ROBUST_TOOL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/robust-check-products}
mkdir -p "$cache"

# (a) GDAL through rasterio.
venv="$cache/venv"
if ! "$venv/bin/python" -c "import rasterio" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet rasterio
fi
"$venv/bin/python" - "$dir" <<'PY'
import json, math, sys
import rasterio
d = sys.argv[1]
meta = json.load(open(f"{d}/dem.json"))
errors = []
with rasterio.open(f"{d}/dem.tif") as ds:
    if ds.count != 1:
        errors.append(f"{ds.count} bands, want 1")
    if ds.dtypes[0] != "float32":
        errors.append(f"dtype {ds.dtypes[0]}, want float32")
    if ds.nodata is None or not math.isnan(ds.nodata):
        errors.append(f"nodata {ds.nodata}, want nan")
    t = ds.transform
    cell = meta["cell_m"]
    x_min, y_min = meta["origin_m"]
    y_max = y_min + meta["height"] * cell
    checks = [
        ("pixel width", t.a, cell), ("pixel height", t.e, -cell),
        ("origin x", t.c, x_min), ("origin y (north edge)", t.f, y_max),
        ("width", ds.width, meta["width"]), ("height", ds.height, meta["height"]),
        ("row rotation", t.b, 0.0), ("column rotation", t.d, 0.0),
    ]
    for name, got, want in checks:
        if abs(got - want) > 1e-9 * max(1.0, abs(want)):
            errors.append(f"{name} {got} != dem.json {want}")
    band = ds.read(1)
    valid = int((~__import__("numpy").isnan(band)).sum())
    masked = ds.read(1, masked=True)
    if int(masked.count()) != valid:
        errors.append(f"GDAL masks {band.size - int(masked.count())} cells but {band.size - valid} are NaN")
if errors:
    print("dem.tif: FAIL: " + "; ".join(errors))
    sys.exit(1)
print(f"dem.tif: OK (GDAL {rasterio.__gdal_version__}: float32, nodata nan, cell {cell} m, "
      f"origin ({x_min}, {y_min}), {valid} valid cells)")
PY

# (b) Khronos glTF validator.
node_dir="$cache/node"
if [ ! -d "$node_dir/node_modules/gltf-validator" ]; then
    mkdir -p "$node_dir"
    npm install --silent --no-audit --no-fund --prefix "$node_dir" gltf-validator >/dev/null
fi
NODE_PATH="$node_dir/node_modules" node - "$dir/mesh.glb" <<'JS'
const fs = require('fs');
const validator = require('gltf-validator');
const path = process.argv[2];
validator.validateBytes(new Uint8Array(fs.readFileSync(path)), { maxIssues: 50 })
  .then((report) => {
    const i = report.issues;
    for (const m of i.messages) console.log(`  ${m.severity === 0 ? 'error' : 'note'} ${m.code}: ${m.message} ${m.pointer || ''}`);
    if (i.numErrors > 0) {
      console.log(`mesh.glb: FAIL: ${i.numErrors} errors, ${i.numWarnings} warnings (validator ${report.validatorVersion})`);
      process.exit(1);
    }
    console.log(`mesh.glb: OK (glTF validator ${report.validatorVersion}: 0 errors, ${i.numWarnings} warnings, ${i.numInfos} infos)`);
  })
  .catch((e) => { console.log(`mesh.glb: FAIL: ${e}`); process.exit(1); });
JS
