//! The lander's configuration: every limit the flight software applies, with the paper's
//! defaults. Values marked "by telecommand" can be changed in flight.

use hal::Duration;
use nalgebra::Point3;
use protocol::SafetyLimits;

use crate::head_model::HeadModel;
use crate::led_spots::SpotParams;
use crate::localise::LocaliseConfig;
use crate::rover_fix::{FitParams, LayoutError, LedLayout};

/// Bytes read from the link per poll (two full frames), which bounds the commands per poll.
pub const RX_BYTES_PER_POLL: usize = 2 * protocol::MAX_FRAME_LEN;
/// Shortest housekeeping period accepted by telecommand, milliseconds.
pub const MIN_HOUSEKEEPING_PERIOD_MS: u32 = 100;
/// Default housekeeping period.
pub const DEFAULT_HOUSEKEEPING_PERIOD: Duration = Duration::from_secs(10);
/// Default longest wait for the pan-tilt to settle.
pub const DEFAULT_SETTLE_TIMEOUT: Duration = Duration::from_secs(20);
/// Default longest single rover motion.
pub const DEFAULT_DRIVE_TIMEOUT: Duration = Duration::from_secs(120);
/// Default wait for an image acknowledgement before announcing the image again.
pub const DEFAULT_ACK_TIMEOUT: Duration = Duration::from_secs(30);
/// Default number of announcements of an image before the lander gives up on it.
pub const DEFAULT_MAX_ANNOUNCEMENTS: u8 = 5;
/// Default image rows compressed per poll.
pub const DEFAULT_ROWS_PER_POLL: usize = 32;
/// Default time after an activity ended within which a copy of its command (the ground sending
/// it again because the acknowledgement was lost) is recognised and not executed again. Longer
/// than the ground's retry interval; shorter than a deliberate repeat of the same command.
pub const DEFAULT_DUPLICATE_WINDOW: Duration = Duration::from_secs(120);
/// Default radius of the site within which path poses and predicted rover positions must lie,
/// metres: the survey's 20 m from the cameras plus a margin for a rover near its edge.
pub const DEFAULT_SITE_RADIUS_M: f32 = 25.0;

/// Default safety limits for path execution (by telecommand: `SetLimits`).
pub const DEFAULT_LIMITS: SafetyLimits = SafetyLimits {
    max_deviation_m: 0.25,
    max_heading_error_rad: 0.35,
    max_tether_payout_m: 30.0,
    max_tether_tension_n: 20.0,
    max_lost_fixes: 3,
    max_drive_step_m: 0.5,
};

/// The default LED layout: four LEDs on the top corners of the Nanokhod's payload cab (metres,
/// rover frame R), the same as sim-hw's default rover. The rectangle maps onto itself when
/// turned by 180°, so the fit takes the heading nearest the predicted one (see
/// [`crate::rover_fix::RESIDUAL_TIE_M`]).
pub const DEFAULT_LED_LAYOUT: [[f32; 3]; 4] = [
    [0.10, 0.07, 0.126],
    [0.10, -0.07, 0.126],
    [-0.10, 0.07, 0.126],
    [-0.10, -0.07, 0.126],
];

/// Everything the lander is configured with at boot.
#[derive(Debug, Clone)]
pub struct LanderConfig {
    /// Housekeeping period (by telecommand); zero stops housekeeping.
    pub housekeeping_period: Duration,
    /// Path safety limits (by telecommand).
    pub limits: SafetyLimits,
    /// Head calibration known at boot (by telecommand: `SetCalibration`).
    pub head: Option<HeadModel>,
    /// Localisation tuning and the LED layout.
    pub localise: LocaliseConfig,
    /// Longest wait for the pan-tilt to settle.
    pub settle_timeout: Duration,
    /// Longest single rover motion.
    pub drive_timeout: Duration,
    /// Wait for an image acknowledgement before announcing it again.
    pub ack_timeout: Duration,
    /// Announcements of an image before giving up on it.
    pub max_announcements: u8,
    /// How long after an activity ended a copy of its command is still recognised as a copy.
    pub duplicate_window: Duration,
    /// Image rows compressed per poll.
    pub rows_per_poll: usize,
    /// Radius of the site around the lander within which path poses must lie, metres.
    pub site_radius_m: f32,
    /// Height of the ground at the rover for aiming before the first fix, metres in S.
    pub rover_ground_z_m: f32,
}

/// The default LED layout as a checked [`LedLayout`].
pub fn default_layout() -> Result<LedLayout, LayoutError> {
    let mut points = [Point3::origin(); 4];
    for (p, l) in points.iter_mut().zip(DEFAULT_LED_LAYOUT.iter()) {
        *p = Point3::new(l[0], l[1], l[2]);
    }
    LedLayout::new(&points)
}

impl LanderConfig {
    /// The paper's defaults with the given LED layout. (The telecommand key is not part of the
    /// configuration: [`Lander::boot`](crate::Lander::boot) takes it, so there is one copy.)
    pub fn new(layout: LedLayout) -> Self {
        Self {
            housekeeping_period: DEFAULT_HOUSEKEEPING_PERIOD,
            limits: DEFAULT_LIMITS,
            head: None,
            localise: LocaliseConfig {
                layout,
                search_radius_m: 0.6,
                epipolar_tolerance_px: 2.0,
                spots: SpotParams::default(),
                fit: FitParams::default(),
                settle_timeout: DEFAULT_SETTLE_TIMEOUT,
            },
            settle_timeout: DEFAULT_SETTLE_TIMEOUT,
            drive_timeout: DEFAULT_DRIVE_TIMEOUT,
            ack_timeout: DEFAULT_ACK_TIMEOUT,
            max_announcements: DEFAULT_MAX_ANNOUNCEMENTS,
            duplicate_window: DEFAULT_DUPLICATE_WINDOW,
            rows_per_poll: DEFAULT_ROWS_PER_POLL,
            site_radius_m: DEFAULT_SITE_RADIUS_M,
            rover_ground_z_m: 0.0,
        }
    }
}

/// Whether uplinked safety limits are usable: finite and positive, and at most
/// [`protocol::MAX_LOST_FIXES_LIMIT`] lost fixes.
pub fn limits_valid(l: &SafetyLimits) -> bool {
    [
        l.max_deviation_m,
        l.max_heading_error_rad,
        l.max_tether_payout_m,
        l.max_tether_tension_n,
        l.max_drive_step_m,
    ]
    .iter()
    .all(|v| v.is_finite() && *v > 0.0)
        && l.max_lost_fixes <= protocol::MAX_LOST_FIXES_LIMIT
}
