//! The demo's stage log: each stage of the mission logged with tracing, shown with a progress
//! bar on the terminal, and timed in wall and mission (simulated) time for the report.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use super::report::StageRecord;

/// The stages run so far and the one running.
pub struct Stages {
    /// Finished stages, in order.
    pub records: Vec<StageRecord>,
    bar: Option<ProgressBar>,
    wall: Instant,
    mission: f64,
}

impl Default for Stages {
    fn default() -> Self {
        Self::new()
    }
}

impl Stages {
    /// No stage yet.
    pub fn new() -> Self {
        Self {
            records: Vec::new(),
            bar: None,
            wall: Instant::now(),
            mission: 0.0,
        }
    }

    /// Starts stage `name` with `total` steps (0: a spinner) at mission time `mission_now`.
    pub fn begin(&mut self, name: &'static str, total: u64, mission_now: f64) -> ProgressBar {
        tracing::info!(stage = name, "stage started");
        let bar = crate::cli::logging::bars().add(if total > 0 {
            ProgressBar::new(total)
        } else {
            ProgressBar::new_spinner()
        });
        let style = ProgressStyle::with_template(
            "{prefix:>18} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        bar.set_prefix(name);
        bar.enable_steady_tick(Duration::from_millis(200));
        self.bar = Some(bar.clone());
        self.wall = Instant::now();
        self.mission = mission_now;
        bar
    }

    /// Ends the running stage at mission time `mission_now` with a one-line `outcome`.
    pub fn end(&mut self, name: &str, mission_now: f64, outcome: String) {
        if let Some(bar) = self.bar.take() {
            bar.finish_with_message(outcome.clone());
        }
        let record = StageRecord {
            name: name.to_string(),
            wall_s: self.wall.elapsed().as_secs_f64(),
            mission_s: mission_now - self.mission,
            outcome,
        };
        tracing::info!(
            stage = name,
            wall_s = record.wall_s,
            mission_s = record.mission_s,
            outcome = record.outcome,
            "stage done"
        );
        self.records.push(record);
    }

    /// Records a stage that ran beside others (its wall time overlapped theirs).
    pub fn record_overlapped(&mut self, name: &str, wall_s: f64, outcome: String) {
        tracing::info!(stage = name, wall_s, outcome, "overlapped stage done");
        self.records.push(StageRecord {
            name: name.to_string(),
            wall_s,
            mission_s: 0.0,
            outcome,
        });
    }
}
