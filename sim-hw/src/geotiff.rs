//! The true DEM as a file (DESIGN section 8): a float32 one-band GeoTIFF, north-up rows, with
//! `ModelPixelScaleTag` (33550) = (cell, cell, 0), `ModelTiepointTag` (33922) = raster (0, 0) →
//! S (x_min, y_max, 0), a `GeoKeyDirectoryTag` (34735) declaring a user-defined local model in
//! metres with pixel-is-area, and `GDAL_NODATA` (42113) = "nan"; plus the sibling JSON
//! `robust-dem/1` with the cell size and origin. These are the tags and fields the ground's DEM
//! reader expects, written here with the `tiff` crate because `sim-hw` cannot depend on `ground`.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use tiff::encoder::{TiffEncoder, colortype::Gray32Float};
use tiff::tags::Tag;

use crate::SimError;

/// The DEM metadata format of the sibling JSON.
pub const DEM_FORMAT: &str = "robust-dem/1";

/// The citation in GeoAsciiParamsTag ('|' ends a GeoTIFF ASCII parameter).
const SITE_FRAME_CITATION: &str = "ROBUST site frame S (lander), metres|";

/// A north-up raster in the xy-plane of S: `width × height` cells of side `cell_m`, the outer
/// south-west corner at (x_min, y_min); row 0 is the row of largest y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemGrid {
    /// Smallest x of the outer edge, metres in S.
    pub x_min: f64,
    /// Smallest y of the outer edge, metres in S.
    pub y_min: f64,
    /// Cell side, metres.
    pub cell_m: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

/// Writes `heights` (north-up, row-major, NaN = unseen) as `tif_path` and its sibling JSON
/// (`tif_path` with extension `json`).
pub fn write_dem(tif_path: &Path, grid: &DemGrid, heights: &[f32]) -> Result<(), SimError> {
    let enc = |what: String| SimError::Encode {
        path: tif_path.to_owned(),
        what,
    };
    if heights.len() != grid.width * grid.height {
        return Err(enc(format!(
            "{} heights for a {} × {} grid",
            heights.len(),
            grid.width,
            grid.height
        )));
    }
    let (w, h) = (
        u32::try_from(grid.width).map_err(|_| enc("grid too wide for TIFF".into()))?,
        u32::try_from(grid.height).map_err(|_| enc("grid too tall for TIFF".into()))?,
    );
    let file = File::create(tif_path).map_err(|source| SimError::Io {
        path: tif_path.to_owned(),
        source,
    })?;
    let tiff_err = |e: tiff::TiffError| enc(e.to_string());
    let mut encoder = TiffEncoder::new(BufWriter::new(file)).map_err(tiff_err)?;
    let mut image = encoder.new_image::<Gray32Float>(w, h).map_err(tiff_err)?;
    let y_max = grid.y_min + grid.height as f64 * grid.cell_m;
    let dir = image.encoder();
    dir.write_tag(
        Tag::ModelPixelScaleTag,
        &[grid.cell_m, grid.cell_m, 0.0][..],
    )
    .map_err(tiff_err)?;
    dir.write_tag(
        Tag::ModelTiepointTag,
        &[0.0, 0.0, 0.0, grid.x_min, y_max, 0.0][..],
    )
    .map_err(tiff_err)?;
    // GeoKeyDirectory 1.1.0 with four keys: model type user-defined, raster pixel-is-area,
    // citation in GeoAsciiParams, linear unit metre.
    let keys: [u16; 20] = [
        1,
        1,
        0,
        4, //
        1024,
        0,
        1,
        32767, //
        1025,
        0,
        1,
        1, //
        1026,
        34737,
        SITE_FRAME_CITATION.len() as u16,
        0, //
        3076,
        0,
        1,
        9001,
    ];
    dir.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
        .map_err(tiff_err)?;
    dir.write_tag(Tag::GeoAsciiParamsTag, SITE_FRAME_CITATION)
        .map_err(tiff_err)?;
    dir.write_tag(Tag::GdalNodata, "nan").map_err(tiff_err)?;
    image.write_data(heights).map_err(tiff_err)?;

    let name = tif_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let meta = serde_json::json!({
        "format": DEM_FORMAT,
        "frame": "S",
        "cell_m": grid.cell_m,
        "origin_m": [grid.x_min, grid.y_min],
        "width": grid.width,
        "height": grid.height,
        "rows": "north-up",
        "heights": name,
        "sigma": null,
        "nodata": "nan",
        "units": "m",
    });
    let json_path = tif_path.with_extension("json");
    let text = serde_json::to_string_pretty(&meta).map_err(|e| enc(e.to_string()))?;
    std::fs::write(&json_path, text).map_err(|source| SimError::Io {
        path: json_path,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiff::decoder::{Decoder, DecodingResult};

    #[test]
    fn written_dem_carries_the_geotiff_tags_and_samples() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("truth_dem.tif");
        let grid = DemGrid {
            x_min: -2.0,
            y_min: -1.0,
            cell_m: 0.5,
            width: 3,
            height: 2,
        };
        let heights = [0.0, 1.0, 2.0, f32::NAN, 4.0, 5.0];
        write_dem(&path, &grid, &heights).unwrap();
        let mut d = Decoder::new(File::open(&path).unwrap()).unwrap();
        assert_eq!(d.dimensions().unwrap(), (3, 2));
        assert_eq!(
            d.get_tag_f64_vec(Tag::ModelTiepointTag).unwrap(),
            vec![0.0, 0.0, 0.0, -2.0, 0.0, 0.0]
        );
        assert_eq!(
            d.get_tag_f64_vec(Tag::ModelPixelScaleTag).unwrap(),
            vec![0.5, 0.5, 0.0]
        );
        assert_eq!(d.get_tag_ascii_string(Tag::GdalNodata).unwrap(), "nan");
        let DecodingResult::F32(v) = d.read_image().unwrap() else {
            panic!("not f32")
        };
        assert_eq!(v[4], 4.0);
        assert!(v[3].is_nan());
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path.with_extension("json")).unwrap())
                .unwrap();
        assert_eq!(meta["format"], "robust-dem/1");
        assert_eq!(meta["heights"], "truth_dem.tif");
    }
}
