//! `twip diagnose LOG`: the sim-to-real gap of a run log, as Markdown on stdout, and as JSON
//! and HTML on request. `--self-check` runs the self-check of the library's `selfcheck`.

use crate::Failure;
use std::path::Path;
use twip_selfcheck::balancing as selfcheck;

/// What `twip diagnose LOG` was asked.
pub struct LogDiagnosis<'a> {
    pub log: &'a Path,
    pub model: Option<&'a Path>,
    pub columns: Option<&'a str>,
    pub drive: Option<&'a Path>,
    pub given: Option<&'a Path>,
    pub json: Option<&'a Path>,
    pub html: Option<&'a Path>,
    pub keep_disturbances: bool,
}

pub fn diagnose(a: &LogDiagnosis) -> Result<(), String> {
    let LogDiagnosis {
        log,
        model,
        columns,
        drive,
        given,
        json,
        html: html_out,
        keep_disturbances,
    } = *a;
    use std::io::IsTerminal;
    if let Some(m) = model {
        let text = std::fs::read_to_string(m).map_err(|e| format!("{}: {e}", m.display()))?;
        if twip_model::drive::DriveParams::is_drive_file(&text) {
            if keep_disturbances || drive.is_some() || given.is_some() {
                return Err(
                    "--keep-disturbances, --drive and --given are not for a drive log (--drive starts a balancing log's diagnosis from a drive report)".into(),
                );
            }
            return diagnose_drive(log, m, &text, columns, json, html_out);
        }
    }
    use twip_model::runlog::{COLUMNS, ColumnMap, RunLog, column_map};
    let map = match columns {
        Some(c) => column_map(c).map_err(|e| {
            // A drive log's map given for a balancing log: the parameter file decides which.
            if twip_model::drivelog::column_map(c).is_ok() {
                format!("--columns: {e}; a drive log's columns need a drive parameter file (--model with a [drive] table)")
            } else {
                format!("--columns: {e}")
            }
        })?,
        None => ColumnMap::identity(COLUMNS),
    };
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let parsed =
        RunLog::parse_mapped(&text, &map, 2).map_err(|e| format!("{}: {e}", log.display()))?;
    let mapped = map.describe();
    if !mapped.is_empty() {
        eprintln!("{}: columns {mapped}", log.display());
    }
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
    let mut report = twip_diagnosis::diagnose(&parsed, &params, &options, &mut progress)?;
    if let Some(path) = given {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let other: twip_diagnosis::Report = serde_json::from_str(&text).map_err(|e| {
            format!(
                "{}: not a balancing diagnosis report (the JSON of `twip diagnose LOG --json PATH`): {e}",
                path.display()
            )
        })?;
        let c = twip_diagnosis::carry::carry_over(&parsed, &params, &other, &options)?;
        report.carried_over = Some((path.display().to_string(), c));
    }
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
    let map = match columns {
        Some(c) => twip_model::drivelog::column_map(c).map_err(|e| format!("--columns: {e}"))?,
        None => twip_model::drivelog::ColumnMap::identity(twip_model::drivelog::COLUMNS),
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
