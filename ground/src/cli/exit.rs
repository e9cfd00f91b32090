//! The exit status of `ground` and how a failure is printed: each cause once, outermost first.

use std::fmt::Write as _;

use planning::PlanError;

use super::plan::PlanCommandError;

/// The run succeeded.
pub const SUCCESS: u8 = 0;
/// A failure that is neither a usage error, a refused plan nor an I/O error.
pub const FAILURE: u8 = 1;
/// The command line is malformed (clap's usage error; a usage message is printed).
pub const USAGE: u8 = 2;
/// The planner found no path: the goal is unreachable, out of tether reach, or the start or
/// goal is off the map, unseen or impassable.
pub const NO_PATH: u8 = 3;
/// A file or socket could not be read or written.
pub const IO: u8 = 4;

/// The exit-status table shown at the end of `ground --help`.
pub const EXIT_STATUS_HELP: &str = "\
Exit status:
  0  success
  1  any other failure (bad file contents, calibration or stereo failed, ...)
  2  usage error: a malformed or missing argument
  3  no path found: the goal is unreachable, beyond the tether, or the start or goal is off the map, unseen or impassable
  4  I/O error: a file or socket could not be read or written";

/// The exit status for `err`: [`NO_PATH`] if the planner refused, else [`IO`] if an I/O error is
/// among its causes, else [`FAILURE`].
pub fn code_for(err: &anyhow::Error) -> u8 {
    let refused = err.chain().any(|cause| {
        cause.downcast_ref::<PlanError>().is_some()
            || matches!(
                cause.downcast_ref::<PlanCommandError>(),
                Some(PlanCommandError::Plan(_))
            )
    });
    if refused {
        NO_PATH
    } else if err
        .chain()
        .any(|cause| cause.downcast_ref::<std::io::Error>().is_some())
    {
        IO
    } else {
        FAILURE
    }
}

/// `err` for the user: "error: " and its message, then each cause on its own line.
pub fn report(err: &anyhow::Error) -> String {
    let mut text = format!("error: {err}");
    for cause in err.chain().skip(1) {
        let _ = write!(text, "\n  caused by: {cause}");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_plan_an_io_error_and_others_get_their_codes() {
        let no_path = anyhow::Error::new(PlanCommandError::Plan(PlanError::Unreachable));
        assert_eq!(code_for(&no_path), NO_PATH);
        let io = anyhow::Error::new(std::io::Error::other("disk gone")).context("writing out.tif");
        assert_eq!(code_for(&io), IO);
        assert_eq!(
            report(&io),
            "error: writing out.tif\n  caused by: disk gone"
        );
        assert_eq!(code_for(&anyhow::anyhow!("bad calibration")), FAILURE);
    }
}
