//! `ground dem`: a survey directory and its calibration in, the terrain products out (DESIGN
//! section 6, stages 2–5): `dem.tif` with its JSON, `sigma.tif`, `hillshade.png`, `ortho.png`,
//! `mesh.glb` and `disparity/pair_NNN.png` (one 8-bit view per pair in its rectified frame,
//! which is the image grown by `DemParams::frame_padding_px` on every side; legend in
//! `disparity/ranges.json`; pair ids are checked safe for file names by `Survey::load`), through [`build_dem_observed`] and [`write_products`]. A progress
//! bar counts the matched pairs (pairs run in parallel, rayon).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use formats::head::HeadModel;
use formats::survey::Survey;
use vision::dem::{Construction, DemError, DemParams, build_dem_observed};
use vision::products::{
    ProductOptions, orthophoto_from_survey, write_disparity_png, write_products,
};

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
    /// How disparities become cell heights.
    #[arg(long, value_enum, default_value_t = Construction::default())]
    pub construction: Construction,
    /// Skip the shadow pass (cells in the sight shadow of a nearer point keep the σ of their
    /// own crossing instead of one that reaches the local ground).
    #[arg(long)]
    pub no_shadow_pass: bool,
    /// In the shadow pass, the steepest slope (rise over run) the hidden ground behind an
    /// occluder is assumed to fall at, past its first 0.3 m; a shadowed cell's σ then reaches
    /// that far down (`ShadowParams::crest_slope`, default 1). 0 assumes nothing (calibrated
    /// far σ, more hidden cells beyond 3σ); larger values make the far σ more pessimistic
    /// (BENCHMARKS.md, DEM).
    #[arg(long)]
    pub shadow_crest_slope: Option<f64>,
    /// The first metres behind where a shadow begins that the crest slope leaves out
    /// (`ShadowParams::crest_free_m`, default 0.3; 0 covers every shadowed cell, at a far σ
    /// several times the errors).
    #[arg(long)]
    pub shadow_crest_free: Option<f64>,
    /// Directory for the products.
    #[arg(long)]
    pub out: PathBuf,
}

impl DemArgs {
    /// Builds the DEM and writes every product; returns a one-line summary.
    pub fn run(&self) -> Result<String> {
        let started = Instant::now();
        let bad = |v: Option<f64>| v.filter(|s| !(s.is_finite() && *s >= 0.0));
        if let Some(slope) = bad(self.shadow_crest_slope) {
            anyhow::bail!("--shadow-crest-slope {slope} is not a slope: give a finite value ≥ 0");
        }
        if let Some(free) = bad(self.shadow_crest_free) {
            anyhow::bail!(
                "--shadow-crest-free {free} m is not a distance: give a finite value ≥ 0"
            );
        }
        let survey = Survey::load(&self.survey)?;
        let model = HeadModel::load(&self.calib)?;
        let mut params = DemParams {
            construction: self.construction,
            ..DemParams::around_head(self.half_extent, self.cell)?
        };
        if self.no_shadow_pass {
            params.shadow = None;
        }
        if let Some(shadow) = &mut params.shadow {
            shadow.crest_slope = self.shadow_crest_slope.unwrap_or(shadow.crest_slope);
            shadow.crest_free_m = self.shadow_crest_free.unwrap_or(shadow.crest_free_m);
        }
        let disparity_dir = self.out.join("disparity");
        std::fs::create_dir_all(&disparity_dir)
            .with_context(|| format!("creating {}", disparity_dir.display()))?;
        let bar = super::logging::bars().add(ProgressBar::new(survey.pairs().len() as u64));
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{bar:30}] {pos}/{len} pairs matched ({elapsed})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        let ranges = Mutex::new(BTreeMap::new());
        let result = build_dem_observed(&survey, &model, &params, &|pair, disparity| {
            let path = disparity_dir.join(format!("pair_{}.png", pair.id));
            let range =
                write_disparity_png(&path, disparity).map_err(|e| DemError::PairProduct {
                    pair: pair.id.clone(),
                    reason: format!("{}: {e}", path.display()),
                })?;
            if let Ok(mut ranges) = ranges.lock() {
                ranges.insert(
                    pair.id.clone(),
                    range.map(|r| serde_json::json!({"grey_1_px": r.min, "grey_255_px": r.max})),
                );
            }
            bar.inc(1);
            Ok(())
        });
        bar.finish_and_clear();
        let result = result?;
        let legend = serde_json::json!({
            "what": "residual disparity on the ground-plane transformed rectified pair, pixels; grey 0 = unknown",
            "pairs": ranges.into_inner().unwrap_or_default(),
        });
        let legend_path = disparity_dir.join("ranges.json");
        std::fs::write(&legend_path, serde_json::to_string_pretty(&legend)?)
            .with_context(|| format!("writing {}", legend_path.display()))?;
        let built = started.elapsed();
        let ortho = orthophoto_from_survey(&result.dem, &survey, &model)
            .context("building the orthophoto")?;
        let paths = write_products(&self.out, &result.dem, &ortho, &ProductOptions::default())?;
        let heights = result.dem.heights();
        let filled = heights.iter().filter(|h| h.is_finite()).count();
        Ok(format!(
            "DEM {} × {} cells of {} m ({}) from {} pairs, {filled} filled ({:.1} %), built in \
             {:.1} s, products in {:.1} s; wrote {} and {} disparity PNGs",
            params.grid.width,
            params.grid.height,
            self.cell,
            super::value_name(&self.construction),
            result.pairs.len(),
            100.0 * filled as f64 / heights.len().max(1) as f64,
            built.as_secs_f64(),
            (started.elapsed() - built).as_secs_f64(),
            paths.dem.display(),
            result.pairs.len(),
        ))
    }
}
