//! The demo's report: `report.json` (every figure, machine-readable) and `report.md` (the same
//! for a reader).

use std::path::Path;

use serde::Serialize;

use super::dem_check::DemBandRecord;
use super::traverse::TraverseRecord;
use station::daemon::LinkStats;

/// The DEM built from the downlinked survey with the downlinked images' calibration.
#[derive(Clone, Debug, Serialize)]
pub struct DemRecord {
    /// Cell side, metres.
    pub cell_m: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Filled share of all cells.
    pub filled_share: f64,
    /// Figures against the simulator's true terrain per range band.
    pub bands: Vec<DemBandRecord>,
    /// Product files written (relative to the output directory).
    pub products: Vec<String>,
}

/// One stage of the mission as it ran.
#[derive(Clone, Debug, Serialize)]
pub struct StageRecord {
    /// Stage name.
    pub name: String,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Mission (simulated) seconds that passed during it.
    pub mission_s: f64,
    /// One line on what it produced.
    pub outcome: String,
}

/// Calibration errors against the simulator's truth, degrees (paper section 2.3 metrics).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct CalibrationErrorRecord {
    /// Angle between the rotation axes of `left_from_right`.
    pub rotation_axis_deg: f64,
    /// Difference of the rotation angles of `left_from_right`.
    pub rotation_angle_deg: f64,
    /// Angle between the tilt axes.
    pub tilt_axis_deg: f64,
    /// Angle between the pan axes.
    pub pan_axis_deg: f64,
    /// Angle between the baseline directions.
    pub baseline_direction_deg: f64,
}

impl From<vision::calib::report::CalibrationErrors> for CalibrationErrorRecord {
    fn from(e: vision::calib::report::CalibrationErrors) -> Self {
        Self {
            rotation_axis_deg: e.rotation_axis_deg,
            rotation_angle_deg: e.rotation_angle_deg,
            tilt_axis_deg: e.tilt_axis_deg,
            pan_axis_deg: e.pan_axis_deg,
            baseline_direction_deg: e.baseline_direction_deg,
        }
    }
}

/// The link as both ends saw it.
#[derive(Clone, Debug, Serialize)]
pub struct LinkRecord {
    /// Bytes the lander put on the downlink (framing, headers, retransmissions included).
    pub downlink_bytes_sent: u64,
    /// Bytes the ground put on the uplink.
    pub uplink_bytes_sent: u64,
    /// Image bytes (each counted once) plus telemetry payload bytes received.
    pub useful_bytes: u64,
    /// `useful_bytes / downlink_bytes_sent`.
    pub useful_share: f64,
    /// `1 - useful_share`: headers, framing, CRC, retransmissions, losses.
    pub overhead_share: f64,
    /// Frames the emulator lost on the downlink.
    pub downlink_frames_lost: u64,
    /// Frames it corrupted.
    pub downlink_frames_corrupted: u64,
    /// The daemon's counters.
    pub daemon: LinkStats,
}

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct DemoReport {
    /// Image size, pixels (square).
    pub image_size: u32,
    /// Survey positions (stereo pairs).
    pub pairs: usize,
    /// Images downlinked and archived.
    pub images: usize,
    /// Compressed bytes of all images.
    pub compressed_bytes: u64,
    /// Raw bytes they would take at 16 bits a pixel.
    pub raw_bytes: u64,
    /// Whether every archived image is byte-identical to what the lander stored.
    pub images_byte_identical: bool,
    /// The stages, in order.
    pub stages: Vec<StageRecord>,
    /// Stages of the mission that did not run this time, and why (empty when all ran).
    pub stages_not_run: Vec<(String, String)>,
    /// Errors of the joint calibration against the truth.
    pub calibration_joint: Option<CalibrationErrorRecord>,
    /// Errors of the paper's calibration method against the truth.
    pub calibration_paper: Option<CalibrationErrorRecord>,
    /// The DEM and its figures against the truth.
    pub dem: Option<DemRecord>,
    /// The traverse: plan, execution, comparison.
    pub traverse: Option<TraverseRecord>,
    /// The link.
    pub link: LinkRecord,
    /// Mission (simulated) time, seconds.
    pub mission_time_s: f64,
    /// Wall-clock time, seconds.
    pub wall_time_s: f64,
    /// Simulated seconds per wall second the simulation was allowed to run at.
    pub speedup: f64,
}

impl DemoReport {
    /// Writes `report.json` and `report.md` into `dir`.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let json = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(dir.join("report.json"), json)?;
        std::fs::write(dir.join("report.md"), self.markdown())
    }

    /// The human-readable report.
    pub fn markdown(&self) -> String {
        let mut md = String::new();
        let mut line = |s: String| {
            md.push_str(&s);
            md.push('\n');
        };
        line("# ROBUST mission demo".into());
        line(String::new());
        line(format!(
            "Simulated lander (`lander` on `sim-hw`) behind the link emulator on a loopback TCP \
             socket, the ground daemon on the other side. {} × {} images, {} stereo pairs.",
            self.image_size, self.image_size, self.pairs
        ));
        line(String::new());
        line(format!(
            "Mission time **{:.0} s**, wall time **{:.1} s** (simulation capped at {:.0}× the \
             wall clock).",
            self.mission_time_s, self.wall_time_s, self.speedup
        ));
        line(String::new());
        line("## Stages".into());
        line(String::new());
        line("| stage | wall s | mission s | outcome |".into());
        line("|---|---:|---:|---|".into());
        for s in &self.stages {
            line(format!(
                "| {} | {:.1} | {:.0} | {} |",
                s.name, s.wall_s, s.mission_s, s.outcome
            ));
        }
        if !self.stages_not_run.is_empty() {
            line(String::new());
            line("Not run:".into());
            for (name, why) in &self.stages_not_run {
                line(format!("- {name}: {why}"));
            }
        }
        line(String::new());
        line("## Downlink".into());
        line(String::new());
        line(format!(
            "{} images, {} compressed bytes ({:.2}:1 against 16-bit raw); archive byte-identical \
             to the lander's mass memory: **{}**.",
            self.images,
            self.compressed_bytes,
            self.raw_bytes as f64 / self.compressed_bytes.max(1) as f64,
            self.images_byte_identical
        ));
        let l = &self.link;
        line(String::new());
        line("| link | value |".into());
        line("|---|---:|".into());
        for (k, v) in [
            ("downlink bytes sent", l.downlink_bytes_sent.to_string()),
            ("uplink bytes sent", l.uplink_bytes_sent.to_string()),
            (
                "useful bytes (image + telemetry payload)",
                l.useful_bytes.to_string(),
            ),
            ("useful share", format!("{:.1} %", 100.0 * l.useful_share)),
            (
                "overhead share",
                format!("{:.1} %", 100.0 * l.overhead_share),
            ),
            (
                "downlink frames lost / corrupted",
                format!(
                    "{} / {}",
                    l.downlink_frames_lost, l.downlink_frames_corrupted
                ),
            ),
            (
                "retransmission requests",
                l.daemon.retransmission_requests.to_string(),
            ),
            (
                "chunks requested again",
                l.daemon.chunks_requested.to_string(),
            ),
            ("duplicate chunks", l.daemon.duplicate_chunks.to_string()),
            ("telecommand retries", l.daemon.command_retries.to_string()),
            (
                "packets rejected by the ground",
                l.daemon.packets_rejected.to_string(),
            ),
            (
                "sequence gaps (packets)",
                l.daemon.sequence_gaps.to_string(),
            ),
        ] {
            line(format!("| {k} | {v} |"));
        }
        line(String::new());
        line("## Calibration against the simulator's truth".into());
        line(String::new());
        match (&self.calibration_joint, &self.calibration_paper) {
            (Some(j), Some(p)) => {
                line("| error (degrees) | joint refinement | paper's method |".into());
                line("|---|---:|---:|".into());
                for (k, a, b) in [
                    ("rotation axis", j.rotation_axis_deg, p.rotation_axis_deg),
                    ("rotation angle", j.rotation_angle_deg, p.rotation_angle_deg),
                    ("tilt axis", j.tilt_axis_deg, p.tilt_axis_deg),
                    ("pan axis", j.pan_axis_deg, p.pan_axis_deg),
                    (
                        "baseline direction",
                        j.baseline_direction_deg,
                        p.baseline_direction_deg,
                    ),
                ] {
                    line(format!("| {k} | {a:.4} | {b:.4} |"));
                }
            }
            _ => line("Calibration did not run.".into()),
        }
        self.dem_markdown(&mut line);
        self.traverse_markdown(&mut line);
        md
    }
}

impl DemoReport {
    fn dem_markdown(&self, line: &mut impl FnMut(String)) {
        line(String::new());
        line("## DEM against the simulator's true terrain".into());
        line(String::new());
        let Some(d) = &self.dem else {
            line("The DEM was not built.".into());
            return;
        };
        line(format!(
            "{} × {} cells of {} m, {:.1} % filled, from the downlinked survey and its own \
             calibration. Footprint = cells whose true surface point projects into both images of \
             a pair and is hidden by the true terrain from neither of its cameras (cells 10 cm \
             apart checked; the rover's start footprint left out).",
            d.width,
            d.height,
            d.cell_m,
            100.0 * d.filled_share
        ));
        line(String::new());
        line(
            "| range from pan axis | RMSE cm | completeness | median σ cm | cells checked |".into(),
        );
        line("|---|---:|---:|---:|---:|".into());
        for b in &d.bands {
            line(format!(
                "| {}–{} m | {:.2} | {:.1} % | {:.2} | {} |",
                b.from_m,
                b.to_m,
                100.0 * b.rmse_m,
                100.0 * b.completeness,
                100.0 * b.median_sigma_m,
                b.footprint_cells
            ));
        }
        line(String::new());
        line(format!("Products: {}.", d.products.join(", ")));
    }

    fn traverse_markdown(&self, line: &mut impl FnMut(String)) {
        line(String::new());
        line("## Traverse: planned against executed".into());
        line(String::new());
        let Some(t) = &self.traverse else {
            line("The traverse did not run.".into());
            return;
        };
        line(format!(
            "Start fix ({:.3}, {:.3}) m, {:.1}° (true ({:.3}, {:.3}) m, {:.1}°). Rover taken out \
             of the DEM: {}.",
            t.start_fix.x_m,
            t.start_fix.y_m,
            t.start_fix.heading_deg,
            t.start_truth.x_m,
            t.start_truth.y_m,
            t.start_truth.heading_deg,
            t.rover_mask
                .map_or("no (too few cells around it)".to_string(), |m| format!(
                    "{} cells set to the ground plane at z = {:.3} m",
                    m.cells, m.ground_z_m
                ))
        ));
        line(String::new());
        line("| leg | POR | length m | cost | poses / waypoints | outcome | fixes | deviation max / mean cm (fixes) | (truth) | final error cm (fix / truth) |".into());
        line("|---|---|---:|---:|---:|---|---:|---:|---:|---:|".into());
        let cm = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{:.1}", 100.0 * v));
        for l in &t.legs {
            let dev = |d: Option<super::track::Deviation>| {
                d.map_or("—".to_string(), |d| {
                    format!("{:.1} / {:.1}", 100.0 * d.max_m, 100.0 * d.mean_m)
                })
            };
            line(format!(
                "| {} | ({}, {}) | {:.2} | {:.1} | {} / {} | {} | {} | {} | {} | {} / {} |",
                l.path_id,
                l.por_m.0,
                l.por_m.1,
                l.length_m,
                l.cost,
                l.planned_poses,
                l.waypoints,
                l.outcome,
                l.fixes,
                dev(l.deviation_fixes),
                dev(l.deviation_truth),
                cm(l.final_error_fix_m),
                cm(l.final_error_truth_m)
            ));
        }
        if let Some(why) = &t.stopped {
            line(String::new());
            line(format!("The traverse stopped early: {why}."));
        }
    }
}
