//! Resolving a launch file into a [`Plan`]: the one checked way to make a plan. The launcher,
//! `twip simulate`, `design`, `check` and `calibrate`, the self-checks and the benches all
//! come through here, so a plan no check has seen cannot exist.

use super::*;

/// What a command line changes of a launch file before it is resolved.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    /// `--duration`: simulated seconds (replaces `run.duration_s`).
    pub duration_s: Option<f64>,
    /// `--clock`: replaces `run.clock`.
    pub clock: Option<Clock>,
}

/// Why a launch file does not resolve into a plan; each message names the file (and the
/// field, the role or the swap) as the user sees it.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanError {
    /// The launch file cannot be read.
    Read(String),
    /// The launch file, or a command-line override of it, is invalid: every problem, by line
    /// and field.
    Invalid(String),
    /// The parameter file the launch file names does not load.
    Params(String),
    /// A role's `executable` does not exist.
    MissingExecutable(String),
    /// The control law cannot be designed (or is not valid at the run's rate).
    Design(String),
    /// A scheduled swap (`[[swap]]`) cannot be done.
    Swap(String),
}

impl std::fmt::Display for PlanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlanError::Read(m)
            | PlanError::Invalid(m)
            | PlanError::Params(m)
            | PlanError::MissingExecutable(m)
            | PlanError::Design(m)
            | PlanError::Swap(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for PlanError {}

impl From<PlanError> for String {
    fn from(e: PlanError) -> String {
        e.to_string()
    }
}

impl Plan {
    /// Reads, validates and resolves a launch file into a plan with the iceoryx2 `prefix`;
    /// nothing is started. Scheduled swaps are applied one after the other here too, so a
    /// swap the launch file cannot do is refused before anything starts.
    pub fn resolve(
        file: &Path,
        o: &Overrides,
        prefix: &str,
    ) -> std::result::Result<Plan, PlanError> {
        let shown = file.display().to_string();
        let text = std::fs::read_to_string(file).map_err(|e| {
            let hint = if file == Path::new("launch/desktop.toml") {
                " (the default launch file is relative to the repository root: run from there or name a file)"
            } else {
                ""
            };
            PlanError::Read(format!("{shown}: {e}{hint}"))
        })?;
        let base_dir = file
            .parent()
            .map(|p| {
                if p.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    p
                }
            })
            .unwrap_or(Path::new("."));
        Plan::resolve_text(&text, &shown, base_dir, o, prefix)
    }

    /// The same for a launch file's `text`, shown as `shown` in messages, its relative paths
    /// relative to `base_dir` (a built-in launch file, one a self-check or bench writes).
    pub fn resolve_text(
        text: &str,
        shown: &str,
        base_dir: &Path,
        o: &Overrides,
        prefix: &str,
    ) -> std::result::Result<Plan, PlanError> {
        let launch =
            LaunchFile::parse(text, shown).map_err(|e| PlanError::Invalid(e.to_string()))?;
        Plan::from_launch(launch, shown, base_dir, o, prefix)
    }

    /// The same for a launch file already read (a self-check's, its pushes set in code): it
    /// is validated again, as a file would be.
    pub fn from_launch(
        mut launch: LaunchFile,
        shown: &str,
        base_dir: &Path,
        o: &Overrides,
        prefix: &str,
    ) -> std::result::Result<Plan, PlanError> {
        if let Some(d) = o.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(PlanError::Invalid(format!(
                    "--duration must be a positive number of seconds, got {d}"
                )));
            }
            launch.run.duration_s = Some(d);
            launch.validate().map_err(|problems| {
                PlanError::Invalid(format!(
                    "with --duration {d}: {}",
                    Problem::report(&problems, shown, None)
                ))
            })?;
        }
        if let Some(c) = o.clock {
            launch.run.clock = c;
        }
        launch
            .validate()
            .map_err(|problems| PlanError::Invalid(Problem::report(&problems, shown, None)))?;
        let base_dir = base_dir
            .canonicalize()
            .map_err(|e| PlanError::Read(format!("{shown}: {e}")))?;
        let params = match &launch.run.params {
            Some(p) => {
                Params::load(&base_dir.join(p)).map_err(|e| PlanError::Params(e.to_string()))?
            }
            None => Params::thesis(),
        };
        let margin = launch.estimator.faults.rail_margin_v;
        if margin >= params.sensors.supply_v / 4.0 {
            return Err(PlanError::Invalid(format!(
                "{shown}: field `estimator.faults.rail_margin_v`: {margin} V would put every reading at a rail: it must be below a quarter of the sensors' supply ({} V, the parameter file's sensors.supply_v)",
                params.sensors.supply_v
            )));
        }
        let plan = Plan {
            launch_file: shown.to_string(),
            base_dir,
            prefix: prefix.to_string(),
            launch,
            params,
            effects: Default::default(),
            run_dir: None,
        };
        for role in twip_interfaces::graph::start_order() {
            if !plan.has_role(role) {
                continue;
            }
            if let Some(exe) = plan.section(role).executable() {
                let path = plan.resolve_path(exe);
                if !path.is_file() {
                    return Err(PlanError::MissingExecutable(format!(
                        "{shown}: [{}] executable `{}` does not exist",
                        role.name(),
                        path.display()
                    )));
                }
            }
        }
        crate::controller::preflight(&plan).map_err(|e| PlanError::Design(e.to_string()))?;
        let mut current = plan.clone();
        for (i, sw) in plan.launch.swap.iter().enumerate() {
            current = current.with_swap(sw).map_err(|e| {
                PlanError::Swap(format!(
                    "{shown}: [[swap]] #{} ({} at {} s): {e}",
                    i + 1,
                    sw.role.name(),
                    sw.at_s
                ))
            })?;
        }
        Ok(plan)
    }
}
