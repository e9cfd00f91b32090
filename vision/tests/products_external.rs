//! The products opened by external tools: the GeoTIFF in GDAL (rasterio) and the glTF in the
//! Khronos validator, through `scripts/check_products.sh` (which installs both).

use std::path::Path;
use std::process::Command;

use formats::dem_raster::{ElevationMap, GridGeometry};
use vision::products::{ProductOptions, Sun, hillshade, write_products};

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn products_open_in_gdal_and_pass_gltf_validator() {
    if !have("pip") && !have("pip3") && !have("npm") {
        println!("SKIPPED: neither pip nor npm is available to install rasterio / gltf-validator");
        return;
    }
    // A 3 m × 2 m rolling DEM at 2 cm, origin off zero, with a NaN hole and a NaN border strip.
    let grid = GridGeometry::new(1.25, -0.75, 0.02, 150, 100).unwrap();
    let mut heights = Vec::new();
    let mut sigma = Vec::new();
    for row in 0..grid.height {
        for col in 0..grid.width {
            let (x, y) = grid.cell_centre(col, row);
            let hole = (x - 2.5).hypot(y - 0.2) < 0.3 || col < 4;
            heights.push(if hole {
                f32::NAN
            } else {
                (0.1 * (2.0 * x).sin() + 0.05 * y) as f32
            });
            sigma.push(if hole { f32::NAN } else { (0.002 * x) as f32 });
        }
    }
    let dem = ElevationMap::new(grid, heights)
        .unwrap()
        .with_sigma(sigma)
        .unwrap();
    let ortho = hillshade(&dem, Sun::default());
    let dir = tempfile::tempdir().unwrap();
    let paths = write_products(dir.path(), &dem, &ortho, &ProductOptions::default()).unwrap();
    for p in [&paths.dem, &paths.dem_json, &paths.hillshade, &paths.ortho] {
        assert!(p.exists(), "{} missing", p.display());
    }
    assert!(paths.sigma.as_ref().is_some_and(|p| p.exists()));
    assert!(paths.mesh.as_ref().is_some_and(|p| p.exists()));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/check_products.sh");
    let out = Command::new("bash")
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "check_products.sh failed:\n{stdout}");
    assert!(stdout.contains("dem.tif: OK") && stdout.contains("mesh.glb: OK"));
}
