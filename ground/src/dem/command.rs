//! `ground dem`: a survey directory and its calibration in, the terrain products out (DESIGN
//! section 6, stages 2–5): `dem.tif` with its JSON, `sigma.tif`, `hillshade.png`, `ortho.png` and
//! `mesh.glb`, through [`build_dem`] and [`write_products`].

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};

use super::{DemParams, build_dem};
use crate::head::HeadModel;
use crate::products::{ProductOptions, orthophoto_from_survey, write_products};
use crate::survey::Survey;

/// Arguments of `ground dem`.
#[derive(Debug, Clone, clap::Args)]
pub struct DemArgs {
    /// The survey directory (survey.json and its PNGs).
    pub survey: PathBuf,
    /// The calibration file (robust-calibration/1, as `ground calibrate` writes it).
    #[arg(long)]
    pub calib: PathBuf,
    /// DEM cell size, metres.
    #[arg(long, default_value_t = 0.02)]
    pub cell: f64,
    /// Half the side of the square DEM around the pan axis, metres (the survey reaches 20 m).
    #[arg(long, default_value_t = 20.0)]
    pub half_extent: f64,
    /// Directory for the products.
    #[arg(long)]
    pub out: PathBuf,
}

impl DemArgs {
    /// Builds the DEM and writes every product; returns a one-line summary.
    pub fn run(&self) -> Result<String> {
        let started = Instant::now();
        let survey = Survey::load(&self.survey)?;
        let model = HeadModel::load(&self.calib)?;
        let params = DemParams::around_head(self.half_extent, self.cell)?;
        let result = build_dem(&survey, &model, &params)?;
        let built = started.elapsed();
        let ortho = orthophoto_from_survey(&result.dem, &survey, &model)
            .context("building the orthophoto")?;
        let paths = write_products(&self.out, &result.dem, &ortho, &ProductOptions::default())?;
        let heights = result.dem.heights();
        let filled = heights.iter().filter(|h| h.is_finite()).count();
        Ok(format!(
            "DEM {} × {} cells of {} m from {} pairs, {filled} filled ({:.1} %), built in {:.1} s, \
             products in {:.1} s; wrote {}",
            params.grid.width,
            params.grid.height,
            self.cell,
            result.pairs.len(),
            100.0 * filled as f64 / heights.len().max(1) as f64,
            built.as_secs_f64(),
            (started.elapsed() - built).as_secs_f64(),
            paths.dem.display(),
        ))
    }
}
