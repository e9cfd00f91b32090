//! `ground calibrate SURVEY_DIR --out calib.json`: the calibration from the command line, with a
//! progress bar and a summary on the terminal.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use formats::calibration::CalibrationFile;
use formats::head::HeadModel;
use formats::survey::Survey;
use vision::calib::Stage;
use vision::calib::pipeline::{CalibrationConfig, CalibrationInput, calibrate};
use vision::calib::report::{compare, residuals, summary};

/// Which estimate to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// The joint refinement of the whole chain (default).
    Joint,
    /// The paper's method: relative pose, then the axis iteration.
    Paper,
}

/// Arguments of `ground calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The survey directory (survey.json and the pair images).
    pub survey_dir: PathBuf,
    /// Where to write the calibration (robust-calibration/1).
    #[arg(long)]
    pub out: PathBuf,
    /// Which estimate to write.
    #[arg(long, value_enum, default_value_t = Method::Joint)]
    pub method: Method,
    /// Compare with a true calibration (e.g. the simulator's truth.json) and print the errors.
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

impl CalibrateArgs {
    /// Runs the calibration and writes the file.
    pub fn run(&self) -> anyhow::Result<()> {
        let bar = super::logging::bars().add(ProgressBar::new(6));
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{bar:30}] {pos}/{len} {msg} ({elapsed})")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(Stage::Load.name());
        let t0 = Instant::now();
        let survey = Survey::load(&self.survey_dir)
            .with_context(|| format!("reading the survey in {}", self.survey_dir.display()))?;
        let input = CalibrationInput::from_survey(&survey)?;
        bar.inc(1);
        let progress = |stage: Stage| {
            bar.set_message(stage.name());
            if stage != Stage::Features {
                bar.inc(1);
            }
        };
        let calibration = calibrate(&input, &CalibrationConfig::default(), &progress)
            .with_context(|| format!("calibrating the survey in {}", self.survey_dir.display()))?;
        bar.finish_and_clear();
        let model = match self.method {
            Method::Joint => &calibration.joint,
            Method::Paper => &calibration.paper,
        };
        let file = CalibrationFile::from_model(model, residuals(&calibration));
        file.save(&self.out)?;
        print!("{}", summary(&calibration));
        if !calibration.skipped_pairs.is_empty() {
            println!(
                "skipped      pairs {} (too little texture)",
                calibration.skipped_pairs.join(", ")
            );
        }
        if let Some(truth_path) = &self.truth {
            let truth = HeadModel::load(truth_path)?;
            for (name, m) in [("paper", &calibration.paper), ("joint", &calibration.joint)] {
                let e = compare(m, &truth);
                println!(
                    "vs truth ({name}): rotation axis {:.4}°, rotation angle {:.4}°, tilt axis {:.4}°, pan axis {:.4}°",
                    e.rotation_axis_deg, e.rotation_angle_deg, e.tilt_axis_deg, e.pan_axis_deg
                );
            }
        }
        println!(
            "wrote {} ({} estimate) in {:.2} s",
            self.out.display(),
            super::value_name(&self.method),
            t0.elapsed().as_secs_f64()
        );
        Ok(())
    }
}
