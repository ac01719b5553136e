//! `twip diagnose LOG`: the sim-to-real gap of a run log, as Markdown on stdout, and as JSON
//! and HTML on request. `--self-check` runs the self-check of the library's `selfcheck`.

use crate::Failure;
use std::path::Path;
use twip::selfcheck;

pub fn diagnose(
    log: &Path,
    model: Option<&Path>,
    json: Option<&Path>,
    html_out: Option<&Path>,
    keep_disturbances: bool,
) -> Result<(), String> {
    use std::io::{IsTerminal, Write};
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
    let tty = std::io::stderr().is_terminal();
    let started = std::time::Instant::now();
    let mut progress = |done: usize, total: usize, what: &str| {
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
    };
    let options = twip_diagnosis::Options {
        keep_disturbances,
        ..Default::default()
    };
    let report = twip_diagnosis::diagnose(&parsed, &params, &options, &mut progress)?;
    if tty {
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
        let page = crate::html::report(&report, &data, &log.display().to_string())?;
        std::fs::write(path, page).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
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
        return Err(Failure::bad_input(format!(
            "unknown self-check case `{c}`; allowed: {} (and, by name only, {})",
            selfcheck::cases().join(", "),
            selfcheck::EXTRA_CASES.join(", ")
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
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&results).expect("results serialise");
        std::fs::write(path, text + "\n")
            .map_err(|e| Failure::failed(format!("{}: {e}", path.display())))?;
    }
    Ok(if results.iter().all(|r| r.pass) {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    })
}
