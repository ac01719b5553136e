//! `twip diagnose LOG`: the sim-to-real gap of a run log, as Markdown on stdout, and as JSON
//! and HTML on request. `--self-check` runs the self-check of the library's `selfcheck`.

use crate::Failure;
use std::path::Path;
use twip_selfcheck::balancing as selfcheck;

pub fn diagnose(
    log: &Path,
    model: Option<&Path>,
    columns: Option<&str>,
    drive: Option<&Path>,
    json: Option<&Path>,
    html_out: Option<&Path>,
    keep_disturbances: bool,
) -> Result<(), String> {
    use std::io::IsTerminal;
    if let Some(m) = model {
        let text = std::fs::read_to_string(m).map_err(|e| format!("{}: {e}", m.display()))?;
        if twip_model::drive::DriveParams::is_drive_file(&text) {
            if keep_disturbances || drive.is_some() {
                return Err(
                    "--keep-disturbances and --drive are not for a drive log (--drive starts a balancing log's diagnosis from a drive report)".into(),
                );
            }
            return diagnose_drive(log, m, &text, columns, json, html_out);
        }
    }
    if columns.is_some() {
        return Err("--columns maps a drive log's columns: it needs a drive parameter file (--model with a [drive] table); a balancing log has fixed column names (docs/diagnosis.md, \"Run logs\")".into());
    }
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let parsed = twip_model::runlog::RunLog::parse(&text, 2)
        .map_err(|e| format!("{}: {e}", log.display()))?;
    if let Some(note) = parsed.format_note() {
        eprintln!("{}: read as {note}", log.display());
    }
    let params = match model {
        Some(p) => twip_model::Params::load(p).map_err(|e| e.to_string())?,
        None => twip_model::Params::thesis(),
    };
    let mut known = twip_diagnosis::EffectParams::default();
    if let Some(path) = drive {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let report: twip_diagnosis::drive::DriveReport = serde_json::from_str(&text).map_err(|e| {
            format!(
                "{}: not a drive report (the JSON of `twip diagnose LOG --model DRIVE.toml --json PATH`): {e}",
                path.display()
            )
        })?;
        let (e, notes) = twip_diagnosis::drive::known_effects(&report, &params)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        for n in notes {
            eprintln!("{}: {n}", path.display());
        }
        known = e;
    }
    let started = std::time::Instant::now();
    let mut progress = progress_bar();
    let options = twip_diagnosis::Options {
        keep_disturbances,
        known,
        ..Default::default()
    };
    let report = twip_diagnosis::diagnose(&parsed, &params, &options, &mut progress)?;
    if std::io::stderr().is_terminal() {
        eprintln!();
    }
    print!("{}", twip_diagnosis::markdown(&report));
    println!("\n_diagnosed in {:.2} s_", started.elapsed().as_secs_f64());
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report).expect("reports serialise");
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = html_out {
        let data = twip_diagnosis::plot_data(&parsed, &params, &options, &report);
        let page = twip_figures::html::report(&report, &data, &log.display().to_string())?;
        std::fs::write(path, page).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

/// `twip diagnose LOG --model DRIVE.toml`: a single-axis drive log.
fn diagnose_drive(
    log: &Path,
    model: &Path,
    model_text: &str,
    columns: Option<&str>,
    json: Option<&Path>,
    html_out: Option<&Path>,
) -> Result<(), String> {
    use std::io::IsTerminal;
    let params =
        twip_model::drive::DriveParams::from_toml_str(model_text, &model.display().to_string())
            .map_err(|e| e.to_string())?;
    let map: twip_model::drivelog::ColumnMap = match columns {
        Some(c) => c.parse().map_err(|e| format!("--columns: {e}"))?,
        None => Default::default(),
    };
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let parsed = twip_model::drivelog::DriveLog::parse(&text, &map, 2)
        .map_err(|e| format!("{}: {e}", log.display()))?;
    let started = std::time::Instant::now();
    let mut progress = progress_bar();
    let report =
        twip_diagnosis::drive::diagnose_drive(&parsed, &params, &Default::default(), &mut progress)
            .map_err(|e| format!("{}: {e}", log.display()))?;
    if std::io::stderr().is_terminal() {
        eprintln!();
    }
    let mapped = map.describe();
    if !mapped.is_empty() {
        println!("_columns: {mapped}_\n");
    }
    print!("{}", twip_diagnosis::drive::drive_markdown(&report));
    println!("\n_diagnosed in {:.2} s_", started.elapsed().as_secs_f64());
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report).expect("reports serialise");
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = html_out {
        let data =
            twip_diagnosis::drive::drive_plot_data(&parsed, &params, &Default::default(), &report)
                .map_err(|e| format!("{}: {e}", log.display()))?;
        let page = twip_figures::html::drive_report(&report, &data, &log.display().to_string())?;
        std::fs::write(path, page).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

/// The progress bar on stderr while fitting: redrawn in place on a terminal, its last line
/// only otherwise.
fn progress_bar() -> impl FnMut(usize, usize, &str) {
    use std::io::{IsTerminal, Write};
    let tty = std::io::stderr().is_terminal();
    move |done: usize, total: usize, what: &str| {
        let width = 30;
        let filled = (done * width)
            .checked_div(total)
            .unwrap_or(width)
            .min(width);
        let line = format!(
            "fitting [{}{}] {done}/{total} {what}",
            "#".repeat(filled),
            " ".repeat(width - filled)
        );
        let mut err = std::io::stderr().lock();
        if tty {
            let _ = write!(err, "\r\x1b[2K{line}");
        } else if done == total {
            let _ = writeln!(err, "{line}");
        }
        let _ = err.flush();
    }
}

/// `twip diagnose --self-check`: runs the cases, prints the table, writes the JSON; exit code
/// 1 when any case fails.
pub fn self_check(
    seed: u64,
    duration: f64,
    case: Option<&str>,
    generators: &[selfcheck::Generator],
    logs: Option<&std::path::Path>,
    keep_disturbances: bool,
    json: Option<&std::path::Path>,
) -> Result<std::process::ExitCode, Failure> {
    if let Some(c) = case
        && !selfcheck::ALL_CASES.contains(&c)
    {
        let extra = if selfcheck::EXTRA_CASES.is_empty() {
            String::new()
        } else {
            format!(
                " (and, by name only, {})",
                selfcheck::EXTRA_CASES.join(", ")
            )
        };
        return Err(Failure::bad_input(format!(
            "unknown self-check case `{c}`; allowed: {}{extra}",
            selfcheck::cases().join(", "),
        )));
    }
    let results = selfcheck::self_check(
        seed,
        duration,
        case,
        generators,
        logs,
        &twip_diagnosis::Options {
            keep_disturbances,
            ..Default::default()
        },
        true,
    )
    .map_err(Failure::bad_input)?;
    print!("{}", selfcheck::table(&results, seed, duration));
    let passed = results.iter().all(|r| r.pass);
    finish_self_check(&results, passed, json)
}

/// `twip diagnose --self-check --drive-cases`: the drive cases' table; exit code 1 when any fails.
pub fn drive_self_check(
    seed: u64,
    duration: f64,
    case: Option<&str>,
    logs: Option<&Path>,
    json: Option<&Path>,
) -> Result<std::process::ExitCode, Failure> {
    use twip_selfcheck::drive as dsc;
    let results =
        dsc::drive_self_check(seed, duration, case, logs, true).map_err(Failure::bad_input)?;
    print!("{}", dsc::drive_table(&results, seed, duration));
    let passed = results.iter().all(|r| r.pass);
    finish_self_check(&results, passed, json)
}

/// A self-check's end: its results as JSON on request, exit code 1 when a case failed.
fn finish_self_check<T: serde::Serialize>(
    results: &T,
    passed: bool,
    json: Option<&Path>,
) -> Result<std::process::ExitCode, Failure> {
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(results).expect("results serialise");
        std::fs::write(path, text + "\n")
            .map_err(|e| Failure::failed(format!("{}: {e}", path.display())))?;
    }
    Ok(if passed {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    })
}
