//! `twip simulate`: a launch run headless in lockstep, in one process, with unmodelled
//! effects; writes the run log.

use std::path::Path;
use twip_components::plan::{Clock, Overrides, Plan};

/// The run log written without --out.
const DEFAULT_OUT: &str = "run.csv";

pub fn simulate(
    file: &Path,
    effects: Option<&Path>,
    duration: Option<f64>,
    out: Option<&Path>,
) -> Result<(), String> {
    // An explicit --out replaces its file; the default name never replaces an earlier run.
    let out = match out {
        Some(p) => p,
        None if Path::new(DEFAULT_OUT).exists() => {
            return Err(format!(
                "{DEFAULT_OUT} exists (an earlier run log?); pass --out PATH to name the log to \
                 write (an explicit --out replaces its file)"
            ));
        }
        None => Path::new(DEFAULT_OUT),
    };
    let mut plan = Plan::resolve(
        file,
        &Overrides {
            duration_s: duration,
            clock: Some(Clock::Lockstep),
        },
        "twipsim_",
    )?;
    if let Some(fx) = effects {
        plan.effects = twip_model::effects::Effects::load(fx).map_err(|e| e.to_string())?;
        plan.effects
            .check_against(&plan.params, &fx.display().to_string())?;
    }
    let started = std::time::Instant::now();
    let rows = twip_components::simulate::simulate(&plan).map_err(|e| e.to_string())?;
    let mut text = String::with_capacity(rows.len() * 96 + 64);
    text.push_str(twip_model::runlog::header());
    for r in &rows {
        twip_model::runlog::write_row(&mut text, r);
    }
    std::fs::write(out, text).map_err(|e| format!("{}: {e}", out.display()))?;
    let max_tilt = rows.iter().fold(0.0f64, |m, r| m.max(r.tilt.abs()));
    let names = plan.effects.names();
    println!(
        "twip simulate: {} cycles ({:.3} s simulated in {:.2} s) with {} → {} (max |measured tilt| {:.4} rad)",
        rows.len(),
        rows.len() as f64 * plan.period_s(),
        started.elapsed().as_secs_f64(),
        if names.is_empty() {
            "no effects".to_string()
        } else {
            names.join(", ")
        },
        out.display(),
        max_tilt
    );
    Ok(())
}
