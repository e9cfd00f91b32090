//! What an operator reads: `Display` for the answers and outcomes the lander reports, so ground
//! tools never print a Rust `Debug` form ("Some(Accepted)") to a user. Each text is short, lower
//! case, and names the limit or the fault in the words of the mission.

use core::fmt::{self, Display, Formatter};

use crate::telecommand::SafetyLimits;
use crate::telemetry::{ActivityKind, ActivityOutcome, CommandStatus, RejectReason, StopReason};

impl Display for CommandStatus {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        match self {
            Self::Accepted => f.write_str("accepted"),
            Self::Completed => f.write_str("completed"),
            Self::Rejected(reason) => write!(f, "rejected: {reason}"),
            Self::Ended(outcome) => write!(f, "ended: {outcome}"),
        }
    }
}

impl Display for RejectReason {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::BadCrc => "the packet's CRC did not match",
            Self::BadLength => "the packet was truncated or its length field inconsistent",
            Self::BadHeader => "a packet header field was wrong",
            Self::UnknownProtocolVersion => "unknown protocol version",
            Self::TruncatedTag => "the authentication tag was truncated",
            Self::BadTag => "the authentication tag did not verify",
            Self::Replayed => "replayed: this anti-replay counter was already accepted",
            Self::OldCounter => "the anti-replay counter is older than the last accepted one",
            Self::UnknownMessageType => "unknown message type",
            Self::MalformedPayload => "the payload did not decode",
            Self::InvalidParameter => "a parameter is out of range",
            Self::WrongMode => "not allowed in the lander's current mode",
            Self::NotCalibrated => "the lander has no calibration",
            Self::PathIncomplete => "the path is not completely uploaded",
            Self::UnknownImage => "no such image in mass memory",
            Self::HardwareFault => "a hardware fault prevented execution",
            Self::PathConflict => "the chunk differs from the one stored under this path id",
            Self::RecordsLost => {
                "the lander's anti-replay or key records are lost: only a re-keying is accepted"
            }
        })
    }
}

impl Display for ActivityOutcome {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        match self {
            Self::Completed => f.write_str("completed"),
            Self::Failed => f.write_str("failed"),
            Self::Stopped(reason) => write!(f, "stopped: {reason}"),
        }
    }
}

impl Display for StopReason {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Aborted => "aborted by telecommand",
            Self::Deviation => "deviation limit passed",
            Self::Heading => "heading error limit passed",
            Self::TetherPayout => "tether payout limit passed",
            Self::TetherTension => "tether tension limit passed",
            Self::LostFix => "too many failed LED fixes",
            Self::DriveFault => "rover drive fault",
            Self::HardwareFault => "hardware fault",
        })
    }
}

impl Display for ActivityKind {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Survey => "survey",
            Self::Capture => "capture",
            Self::Localise => "localisation",
            Self::Path => "path",
        })
    }
}

impl Display for SafetyLimits {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "deviation {:.2} m, heading {:.1}°, tether payout {:.1} m and tension {:.1} N, \
             {} lost fixes, drive step {:.2} m",
            self.max_deviation_m,
            self.max_heading_error_rad.to_degrees(),
            self.max_tether_payout_m,
            self.max_tether_tension_n,
            self.max_lost_fixes,
            self.max_drive_step_m
        )
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::format;

    use super::*;

    #[test]
    fn answers_read_as_words_not_debug_forms() {
        let stopped = CommandStatus::Ended(ActivityOutcome::Stopped(StopReason::TetherTension));
        assert_eq!(
            format!("{stopped}"),
            "ended: stopped: tether tension limit passed"
        );
        assert_eq!(
            format!("{}", CommandStatus::Rejected(RejectReason::WrongMode)),
            "rejected: not allowed in the lander's current mode"
        );
        let limits = SafetyLimits {
            max_deviation_m: 0.3,
            max_heading_error_rad: 0.5,
            max_tether_payout_m: 25.0,
            max_tether_tension_n: 40.0,
            max_lost_fixes: 3,
            max_drive_step_m: 0.25,
        };
        let text = format!("{limits}");
        assert!(
            text.starts_with("deviation 0.30 m, heading 28.6°"),
            "{text}"
        );
        assert!(!text.contains('{') && !text.contains("max_"), "{text}");
    }
}
