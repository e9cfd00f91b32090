//! Terrain products from a DEM (paper section 3; DESIGN section 6, stage 5; issue 6, item 4).
//!
//! Pure functions, image in → product out, with the file writing at the edge:
//! - [`hillshade`]: Horn-slope Lambertian shading of an [`ElevationMap`] → [`GreyImage`];
//! - [`orthophoto`]: every valid cell sampled from the survey image that sees it best;
//! - [`glb_mesh`]: a binary glTF 2.0 triangulated over the valid cells, textured with the
//!   orthophoto (see [`mesh`] for the S → glTF axis mapping);
//! - [`disparity_png`]: a float disparity map as an 8-bit PNG for people to look at.
//!
//! # Entry point for `ground dem`
//!
//! [`write_products`]`(out_dir, &dem, &ortho, &ProductOptions::default())` writes everything
//! the issue lists into `out_dir`:
//!
//! | file | content |
//! |---|---|
//! | `dem.tif`, `dem.json` | heights, float32 GeoTIFF with NaN nodata, via [`formats::geotiff::write_dem`] |
//! | `dem_sigma.tif`, `sigma.tif` | one-sigma height uncertainty (only when the map has a sigma raster); `dem_sigma.tif` is the name `dem.json` refers to (DESIGN section 8), `sigma.tif` the same bytes under the name |
//! | `hillshade.png` | [`hillshade`] with the options' sun |
//! | `ortho.png` | the orthophoto as given (north-up, one pixel per cell) |
//! | `mesh.glb` | [`glb_mesh`] of the DEM textured with the orthophoto (skipped, `None`, when no triangle has three valid corners) |
//!
//! Disparity PNGs are per pair and written by the stereo stage with [`write_disparity_png`].

mod disparity_png;
mod hillshade;
pub mod mesh;
mod ortho;

use std::path::{Path, PathBuf};

pub use disparity_png::{DisparityRange, disparity_png, write_disparity_png};
pub use hillshade::{Sun, hillshade, hillshade_value};
pub use mesh::{MeshOptions, MeshStats, glb_mesh};
pub use ortho::{OrthoOptions, orthophoto, orthophoto_from_survey};

use formats::dem_raster::ElevationMap;
use formats::geotiff::DemFileError;
use formats::image::{GreyImage, ImageError};
use formats::survey::SurveyError;

/// Why a product could not be made or written. Every file error names the file.
#[derive(Debug, thiserror::Error)]
pub enum ProductError {
    /// The DEM GeoTIFF or its JSON could not be written.
    #[error(transparent)]
    Dem(#[from] DemFileError),
    /// A PNG could not be encoded or written.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// A survey image could not be loaded.
    #[error(transparent)]
    Survey(#[from] SurveyError),
    /// A file could not be written or copied.
    #[error("cannot write {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// An image given for a product does not have the DEM's size.
    #[error("{what} is {got_w} x {got_h} pixels but the DEM grid is {want_w} x {want_h} cells")]
    SizeMismatch {
        /// Which image.
        what: &'static str,
        /// Its width.
        got_w: usize,
        /// Its height.
        got_h: usize,
        /// DEM width.
        want_w: usize,
        /// DEM height.
        want_h: usize,
    },
    /// PNG encoding into memory failed.
    #[error("cannot encode {what} as PNG: {reason}")]
    Encode {
        /// Which image.
        what: &'static str,
        /// The encoder's message.
        reason: String,
    },
    /// A mesh was asked for but no triangle of the DEM has three valid corners.
    #[error("the DEM has no 2 x 2 block with three valid cells: no mesh to write")]
    EmptyMesh,
    /// An option is out of its range.
    #[error("bad product option {name} = {value}: {why}")]
    BadOption {
        /// Option name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// The glTF JSON could not be serialised.
    #[error("cannot serialise the glTF JSON")]
    Json(#[from] serde_json::Error),
}

/// Options of [`write_products`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ProductOptions {
    /// Sun of the hillshade.
    pub sun: Sun,
    /// Mesh options (decimation).
    pub mesh: MeshOptions,
}

/// The files [`write_products`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ProductPaths {
    /// `dem.tif`.
    pub dem: PathBuf,
    /// `dem.json`.
    pub dem_json: PathBuf,
    /// `sigma.tif` (and `dem_sigma.tif` beside it), when the map has a sigma raster.
    pub sigma: Option<PathBuf>,
    /// `hillshade.png`.
    pub hillshade: PathBuf,
    /// `ortho.png`.
    pub ortho: PathBuf,
    /// `mesh.glb`, unless the DEM has no triangle.
    pub mesh: Option<PathBuf>,
    /// What the mesh holds, when written.
    pub mesh_stats: Option<MeshStats>,
}

/// Writes every DEM product into `out_dir` (created if missing); see the module docs for the
/// file list. `ortho` must have one pixel per DEM cell (what [`orthophoto`] returns).
pub fn write_products(
    out_dir: &Path,
    dem: &ElevationMap,
    ortho: &GreyImage,
    options: &ProductOptions,
) -> Result<ProductPaths, ProductError> {
    let grid = dem.grid();
    check_size("orthophoto", ortho, grid.width, grid.height)?;
    std::fs::create_dir_all(out_dir).map_err(|source| ProductError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let dem_path = out_dir.join("dem.tif");
    let files = formats::geotiff::write_dem(&dem_path, dem)?;
    let sigma = match &files.sigma {
        Some(written) => {
            let target = out_dir.join("sigma.tif");
            std::fs::copy(written, &target).map_err(|source| ProductError::Io {
                path: target.clone(),
                source,
            })?;
            Some(target)
        }
        None => None,
    };
    let hillshade_path = out_dir.join("hillshade.png");
    hillshade(dem, options.sun).save_png(&hillshade_path)?;
    let ortho_path = out_dir.join("ortho.png");
    ortho.save_png(&ortho_path)?;
    let mesh_path = out_dir.join("mesh.glb");
    let (mesh, mesh_stats) = match glb_mesh(dem, ortho, &options.mesh) {
        Ok((bytes, stats)) => {
            std::fs::write(&mesh_path, bytes).map_err(|source| ProductError::Io {
                path: mesh_path.clone(),
                source,
            })?;
            (Some(mesh_path), Some(stats))
        }
        Err(ProductError::EmptyMesh) => (None, None),
        Err(e) => return Err(e),
    };
    Ok(ProductPaths {
        dem: files.heights,
        dem_json: files.metadata,
        sigma,
        hillshade: hillshade_path,
        ortho: ortho_path,
        mesh,
        mesh_stats,
    })
}

fn check_size(
    what: &'static str,
    image: &GreyImage,
    width: usize,
    height: usize,
) -> Result<(), ProductError> {
    if image.width == width && image.height == height {
        Ok(())
    } else {
        Err(ProductError::SizeMismatch {
            what,
            got_w: image.width,
            got_h: image.height,
            want_w: width,
            want_h: height,
        })
    }
}

/// An 8-bit grey PNG of `image` (its top 8 significant bits) in memory.
fn encode_png_u8(what: &'static str, image: &GreyImage) -> Result<Vec<u8>, ProductError> {
    let pixels = image.to_u8().into_iter().map(u16::from).collect();
    GreyImage::from_pixels(image.width, image.height, 8, pixels)
        .and_then(|eight| eight.encode_png())
        .map_err(|e| ProductError::Encode {
            what,
            reason: e.to_string(),
        })
}
