//! `ground stereo`: dense stereo on any rectified grey pair of PNG or TIFF files, so that the
//! matchers can be judged on standard benchmarks.

use std::path::PathBuf;
use std::time::Instant;

use formats::image::GreyImage;
use vision::stereo::{Matcher, SgmPaths, StereoError, StereoParams, match_pair};

/// Matcher names on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatcherArg {
    /// Semi-global matching with census cost.
    Sgm,
    /// NCC windows with Cox's dynamic programming (the paper's matcher).
    NccDp,
}

/// Arguments of `ground stereo`.
#[derive(Debug, Clone, clap::Args)]
pub struct StereoArgs {
    /// Rectified left image (8- or 16-bit grey PNG or TIFF).
    pub left: PathBuf,
    /// Rectified right image, same size.
    pub right: PathBuf,
    /// Least disparity searched (left u minus right u), pixels.
    #[arg(long, allow_hyphen_values = true)]
    pub min_disp: i32,
    /// Largest disparity searched, pixels (inclusive). SGM keeps a pixel only when its least
    /// cost lies strictly inside the range, so both ends are never output.
    #[arg(long, allow_hyphen_values = true)]
    pub max_disp: i32,
    /// Matcher.
    #[arg(long, value_enum, default_value = "sgm")]
    pub matcher: MatcherArg,
    /// SGM aggregation paths (5 or 8).
    #[arg(long, default_value_t = 5)]
    pub paths: u8,
    /// Output: float32 TIFF of left disparities, NaN where invalid.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the right→left disparities here.
    #[arg(long)]
    pub out_right: Option<PathBuf>,
    /// Run the matcher this many times and print each run's time (for benchmarks).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Match blank areas too. By default an all-zero area (the fill a rectifier writes where a
    /// rectified pixel falls outside the original image) is no data: disparities landing on it
    /// cost little and come out NaN, as do those of pixels in or beside it.
    #[arg(long)]
    pub keep_blank: bool,
}

impl StereoArgs {
    /// Reads the pair, matches it and writes the disparity TIFF(s); prints one JSON line with the
    /// image size, the density and the matcher time of each run.
    pub fn run(&self) -> Result<(), StereoError> {
        let left = GreyImage::load(&self.left)?;
        let right = GreyImage::load(&self.right)?;
        let mut params = StereoParams::new(self.min_disp, self.max_disp);
        params.matcher = match self.matcher {
            MatcherArg::Sgm => Matcher::Sgm,
            MatcherArg::NccDp => Matcher::NccDp,
        };
        params.mask_fill = !self.keep_blank;
        params.sgm.paths = match self.paths {
            5 => SgmPaths::Five,
            8 => SgmPaths::Eight,
            other => {
                return Err(StereoError::BadParameter(format!(
                    "--paths must be 5 or 8, not {other}"
                )));
            }
        };
        let mut times_ms = Vec::new();
        let mut result = None;
        for _ in 0..self.repeat.max(1) {
            let start = Instant::now();
            result = Some(match_pair(&left, &right, &params)?);
            times_ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
        let Some(disp) = result else {
            return Err(StereoError::BadParameter(
                "--repeat must be at least 1".into(),
            ));
        };
        disp.left.write_tiff(&self.out)?;
        if let Some(path) = &self.out_right {
            disp.right.write_tiff(path)?;
        }
        println!(
            "{}",
            serde_json::json!({
                "width": left.width,
                "height": left.height,
                "disparities": params.disparity_count(),
                "matcher": super::value_name(&self.matcher),
                "density": disp.left.density(),
                "match_ms": times_ms,
            })
        );
        Ok(())
    }
}
