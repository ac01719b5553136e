//! Why a launch could not start, by kind: the CLI exits 2 for what the user gave it (the
//! launch file, the effects file) and 1 for what the machine refused.

use std::fmt;
use std::path::PathBuf;
use twip_components::plan::PlanError;

/// A launch that did not start (nothing ran; anything it created is removed).
#[derive(Debug)]
pub enum LaunchError {
    /// The launch file, its parameter file or a swap is refused.
    Plan(PlanError),
    /// The effects file (`--effects`) is refused.
    Effects(String),
    /// The run directory or the plan could not be written.
    Io { path: PathBuf, message: String },
    /// The emulated robot's device tree could not be made.
    Devices(String),
    /// iceoryx2 refused the launcher's node or one of its ports.
    Ipc(String),
    /// The component executable was not found.
    Executable(String),
}

impl LaunchError {
    /// Whether the user's input is at fault (a file to fix), not the machine.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, LaunchError::Plan(_) | LaunchError::Effects(_))
    }

    pub(crate) fn io(path: &std::path::Path, e: impl fmt::Display) -> LaunchError {
        LaunchError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

impl fmt::Display for LaunchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LaunchError::Plan(e) => write!(f, "{e}"),
            LaunchError::Effects(m)
            | LaunchError::Devices(m)
            | LaunchError::Ipc(m)
            | LaunchError::Executable(m) => f.write_str(m),
            LaunchError::Io { path, message } => write!(f, "{}: {message}", path.display()),
        }
    }
}

impl std::error::Error for LaunchError {}

impl From<PlanError> for LaunchError {
    fn from(e: PlanError) -> Self {
        LaunchError::Plan(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_launch_that_cannot_start_says_whose_fault_it_is() {
        let e = crate::launch(Path::new("/nonexistent/x.toml"), &Default::default()).unwrap_err();
        assert!(
            matches!(e, LaunchError::Plan(_)) && e.is_bad_input(),
            "{e:?}"
        );
        assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
        let io = LaunchError::io(Path::new("/run/x"), "permission denied");
        assert!(!io.is_bad_input());
        assert_eq!(io.to_string(), "/run/x: permission denied");
        assert!(!LaunchError::Ipc("refused".into()).is_bad_input());
    }
}
