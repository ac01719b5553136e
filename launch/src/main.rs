//! `twip`: the launcher of the two-wheeled balancing robot stack, and the entry point of each
//! built-in component process.

mod bench;
mod design;
mod html;
mod introspect;
mod launcher;
mod plots;
mod reproduce;
mod selfcheck;
mod stale;
mod summary;

use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use twip_components::plan::{Clock, Plan};
use twip_interfaces::Role;

#[derive(Parser)]
#[command(
    name = "twip",
    version,
    about = "Two-wheeled balancing robot over iceoryx2 shared memory",
    long_about = "Runs the balancing loop of Bageant's MIT thesis as independent processes \
(sensor acquisition, Kalman filter, control law, motor output, and on a desktop a plant \
simulator) that exchange fixed-size samples over iceoryx2 shared memory.\n\n\
Start here:  twip launch            (the desktop robot, launch/desktop.toml, until Ctrl-C)\n\
             twip launch --duration 10 --clock lockstep"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum ClockArg {
    Realtime,
    Lockstep,
}

#[derive(Subcommand)]
enum Command {
    /// Start every component of a launch file, show a live status line, print a summary.
    ///
    /// Components start downstream first (motor, controller, estimator, sensor) and the plant
    /// simulator last; each must report ready before the next starts. Ctrl-C or SIGTERM stops
    /// them in order, motor output first (0 V). A component that dies is handled by its
    /// role's `[ROLE.supervision] on_failure`: `stop_all` (the default: the run stops),
    /// `restart` (a new instance, after `backoff_s`, up to `max_restarts`) or `ignore`; the
    /// motor output dying always stops the run. `[[swap]]` entries replace components at fixed
    /// simulated times; `twip swap` replaces one while it runs.
    Launch {
        /// Launch file (TOML).
        #[arg(default_value = "launch/desktop.toml")]
        file: PathBuf,
        /// Stop after this many seconds of simulated time (overrides run.duration_s).
        #[arg(long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// Override run.clock.
        #[arg(long, value_enum)]
        clock: Option<ClockArg>,
        /// Also write the summary as JSON to this file.
        #[arg(long, value_name = "PATH")]
        summary_json: Option<PathBuf>,
        /// Simulate unmodelled effects (backlash, friction, delay, …) from this TOML file in the
        /// plant and sensor (see README, "Effects files").
        #[arg(long, value_name = "FILE")]
        effects: Option<PathBuf>,
        /// Record every control cycle to this CSV run log (adds the recorder role).
        #[arg(long, value_name = "PATH")]
        record: Option<PathBuf>,
        /// No live status line.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run a launch headless in lockstep, in one process, with unmodelled effects from an
    /// effects file, and write the run log (CSV). The same role implementations as
    /// `twip launch`, in the pipeline's order; a 60 s log takes well under a second.
    Simulate {
        /// Launch file (needs run.duration_s or --duration).
        file: PathBuf,
        /// Effects the simulated robot has (TOML; see README, "Effects files").
        #[arg(long, value_name = "FILE")]
        effects: Option<PathBuf>,
        /// Simulated seconds (overrides run.duration_s).
        #[arg(long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// The run log to write.
        #[arg(long, value_name = "PATH", default_value = "run.csv")]
        out: PathBuf,
    },
    /// Validate a launch file (and its parameter file and control-law design) without starting
    /// anything; prints the resolved plan as JSON.
    Check {
        #[arg(default_value = "launch/desktop.toml")]
        file: PathBuf,
    },
    /// Print the plant's constants (H1, H2, H3, a, D), its transfer functions with poles and
    /// zeros, controllability, and for a control law its gains or C(s), closed-loop poles
    /// (design model, discretised at the control rate, with back-EMF) and margins.
    Design {
        /// Launch file whose parameters and `[controller]` settings to use; without one, the
        /// built-in Appendix A parameters and the default controller settings at 1 kHz.
        file: Option<PathBuf>,
        /// Which law to analyse (default: the launch file's `law`): lqr, pole_placement, pid,
        /// lead_lag, manual, transfer_function, or all.
        #[arg(long)]
        law: Option<String>,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Recompute the analysis of chapters 2–5 of the thesis as a table of claims (the
    /// thesis's value, ours, whether they agree, the evidence), and with --out write the
    /// figures (root loci, Bode plots, pulse responses) as SVG.
    Reproduce {
        /// Parameter file (default: the built-in Appendix A file).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Machine-readable output: a list of {id, claim, thesis, ours, agrees, evidence}.
        #[arg(long)]
        json: bool,
        /// Folder for the SVG figures.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Diagnose the sim-to-real gap of a run log: the nominal model's held-out prediction
    /// error per signal, where it lies (regimes, bands, worst windows), which unmodelled
    /// effect of the library explains it (fitted, ranked, accepted when significant), and how
    /// far the gap shrinks. Markdown on stdout; a progress bar on stderr while fitting.
    Diagnose {
        /// Run log (CSV; see README, "Run logs"). Not needed with --self-check.
        #[arg(required_unless_present = "self_check")]
        log: Option<PathBuf>,
        /// Check the diagnosis itself: truth logs with each effect of the library at a random
        /// realistic size (seeded), two at once, none, and one outside the library, each
        /// diagnosed without its effects file; prints a pass/fail table. Exit code 1 if any
        /// case fails.
        #[arg(long)]
        self_check: bool,
        /// Self-check: seed of the effect sizes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Self-check: seconds of each truth log.
        #[arg(long, default_value_t = 20.0)]
        duration: f64,
        /// Self-check: run only this case (null, back_emf, input_delay, …).
        #[arg(long)]
        case: Option<String>,
        /// The nominal model's parameter file (default: the project's, as the thesis designed
        /// it: no back-EMF).
        #[arg(long, value_name = "PARAMS")]
        model: Option<PathBuf>,
        /// Also write the report as JSON.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
        /// Also write a self-contained HTML report with SVG figures.
        #[arg(long, value_name = "PATH")]
        html: Option<PathBuf>,
    },
    /// Run one built-in component in this process (the launcher starts these).
    ///
    /// Started by hand against a running launch's plan file, a component joins the launch as
    /// an unmanaged instance: it runs on the live inputs, but nothing acts on its outputs (the
    /// consumers take only the sources the launcher made active, and report the others as
    /// intruders). To replace a running component, use `twip swap`.
    Component {
        /// sensor, estimator, controller, motor, plant or recorder.
        role: String,
        /// The plan file the launcher wrote (its path is printed with RUST_LOG=twip=debug).
        #[arg(long, value_name = "FILE")]
        plan: PathBuf,
        /// Instance number (the launcher numbers its own 0, 1, …); default: $TWIP_INSTANCE, or
        /// an unmanaged number from 128 up.
        #[arg(long)]
        instance: Option<u32>,
    },
    /// Measure the pipeline on this machine: sensor→motor latency percentiles in realtime,
    /// and lockstep speed as a multiple of real time.
    Bench {
        /// Launch file of the realtime measurement.
        #[arg(long, default_value = "launch/desktop.toml")]
        realtime_file: PathBuf,
        /// Launch file of the lockstep measurement (its duration is used).
        #[arg(long, default_value = "launch/lockstep.toml")]
        lockstep_file: PathBuf,
        /// Seconds of the realtime run [default: 30]; with --diagnosis, of each log [default: 60].
        #[arg(long)]
        seconds: Option<f64>,
        /// Number of lockstep runs [default: 5]; with --diagnosis, runs per log [default: 3].
        #[arg(long)]
        runs: Option<usize>,
        /// Benchmark the diagnosis instead: the time `twip diagnose` takes on identification
        /// logs (a null log, back-EMF, back-EMF with an input delay).
        #[arg(long)]
        diagnosis: bool,
        /// Also write the figures as JSON.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
    },
    /// Replace a component of a running launch, make before break.
    ///
    /// The new instance starts, warms up on the live inputs (a controller continues the last
    /// command and hands over smoothly: bumpless transfer; an estimator continues from the
    /// current estimate), the consumers switch to it at a cycle boundary, and the old instance
    /// exits. A swap that cannot be done (unknown role, implementation, law or key; a law that
    /// cannot be designed; a new instance that does not become ready in time) is refused and
    /// changes nothing. Exit code 0 swapped, 1 refused, 2 bad arguments or no launch.
    ///
    /// Examples:
    ///
    ///   twip swap controller --law pole_placement
    ///
    ///   twip swap controller --set torque_limit_nm=2.0 --set lqr.max_state=[1,1,0.1,0.5]
    ///
    ///   twip swap estimator --impl mock
    Swap {
        /// sensor, estimator or controller.
        role: String,
        /// `mock`, `real`, or the path of an executable of your own for the role.
        #[arg(long = "impl", value_name = "mock|real|PATH")]
        implementation: Option<String>,
        /// The controller's law (lqr, pole_placement, pid, lead_lag, manual, transfer_function).
        #[arg(long)]
        law: Option<String>,
        /// A field of the role's launch-file section, dotted for sub-tables (repeatable).
        #[arg(long, value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// How long the new instance runs on the live inputs before the switch, s.
        #[arg(long, value_name = "SECONDS", default_value_t = 0.1)]
        warmup: f64,
        /// The launch (its launcher's PID, see `twip ps`); default: the only one running.
        #[arg(long, value_name = "PID")]
        launch: Option<u32>,
        /// Print the launcher's reply as JSON.
        #[arg(long)]
        json: bool,
    },
    /// List running launches and their components: role, instance, implementation, PID,
    /// state, active or standby, rate, missed deadlines, restarts, intruders.
    Ps {
        #[arg(long, value_name = "PID")]
        launch: Option<u32>,
        #[arg(long)]
        json: bool,
    },
    /// List the topics of a running launch: service, payload type and size, publishers,
    /// subscribers, rate (measured over --window).
    Topics {
        #[arg(long, value_name = "PID")]
        launch: Option<u32>,
        /// Seconds over which rates are counted.
        #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
        window: f64,
        #[arg(long)]
        json: bool,
    },
    /// Print the samples of a topic, decoded in physical units (the units are in the field
    /// names), until Ctrl-C or --count. Every publisher's samples are shown, with their source.
    Echo {
        /// A topic name, e.g. twip/control/torque (see `twip topics`).
        topic: String,
        #[arg(long, value_name = "PID")]
        launch: Option<u32>,
        /// Stop after this many samples.
        #[arg(long, short = 'n')]
        count: Option<u64>,
        /// One JSON object per sample.
        #[arg(long)]
        json: bool,
    },
    /// Measure a topic's rate and period jitter per publisher, from the samples' publish
    /// stamps, every --window seconds until Ctrl-C or --reports.
    Hz {
        /// A topic name, e.g. twip/plant/state.
        topic: String,
        #[arg(long, value_name = "PID")]
        launch: Option<u32>,
        #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
        window: f64,
        /// Stop after this many reports.
        #[arg(long)]
        reports: Option<u64>,
        #[arg(long)]
        json: bool,
    },
    /// Remove iceoryx2 resources and run directories left behind by twip launches whose
    /// launcher has died.
    Clean,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Launch {
            file,
            duration,
            clock,
            summary_json,
            effects,
            record,
            quiet,
        } => {
            twip_components::runtime::init_logging();
            let clock = clock.map(|c| match c {
                ClockArg::Realtime => Clock::Realtime,
                ClockArg::Lockstep => Clock::Lockstep,
            });
            let opts = launcher::Options {
                duration,
                effects,
                record,
                clock,
                summary_json,
                quiet,
            };
            match launcher::launch(&file, &opts) {
                Ok(code) => code,
                Err(e) => {
                    eprintln!("twip launch: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Simulate {
            file,
            effects,
            duration,
            out,
        } => match simulate(&file, effects.as_deref(), duration, &out) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("twip simulate: {e}");
                ExitCode::from(2)
            }
        },
        Command::Check { file } => match launcher::resolve(&file, None, None, "twipcheck_") {
            Ok(plan) => {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&plan).expect("plans serialise")
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("twip check: {e}");
                ExitCode::from(2)
            }
        },
        Command::Component {
            role,
            plan,
            instance,
        } => {
            let Some(role) = Role::from_name(&role) else {
                eprintln!(
                    "twip component: unknown role `{role}`; allowed: sensor, estimator, controller, motor, plant, recorder"
                );
                return ExitCode::from(2);
            };
            let instance = instance
                .or_else(|| std::env::var("TWIP_INSTANCE").ok()?.parse().ok())
                .unwrap_or(
                    twip_interfaces::UNMANAGED_INSTANCE_BASE
                        + std::process::id() % twip_interfaces::UNMANAGED_INSTANCE_BASE,
                );
            if instance > twip_interfaces::MAX_INSTANCE {
                eprintln!(
                    "twip component: --instance must be 0…{}, got {instance}",
                    twip_interfaces::MAX_INSTANCE
                );
                return ExitCode::from(2);
            }
            let result = Plan::read(&plan)
                .and_then(|p| twip_components::run_component(role, instance, p, &plan));
            match result {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("twip component {}: {e}", role.name());
                    ExitCode::FAILURE
                }
            }
        }
        Command::Design { file, law, json } => {
            match design::design(file.as_deref(), law.as_deref(), json) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("twip design: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Diagnose {
            log,
            self_check,
            seed,
            duration,
            case,
            model,
            json,
            html,
        } => {
            if self_check {
                if let Some(c) = &case
                    && !selfcheck::CASES.contains(&c.as_str())
                    && !selfcheck::EXTRA_CASES.contains(&c.as_str())
                {
                    eprintln!(
                        "twip diagnose: unknown self-check case `{c}`; allowed: {} (and, by name only, {})",
                        selfcheck::CASES.join(", "),
                        selfcheck::EXTRA_CASES.join(", ")
                    );
                    return ExitCode::from(2);
                }
                return match selfcheck::self_check(seed, duration, case.as_deref(), true) {
                    Ok(results) => {
                        print!("{}", selfcheck::table(&results, seed, duration));
                        if let Some(path) = json {
                            let text =
                                serde_json::to_string_pretty(&results).expect("results serialise");
                            if let Err(e) = std::fs::write(&path, text + "\n") {
                                eprintln!("twip diagnose: {}: {e}", path.display());
                                return ExitCode::FAILURE;
                            }
                        }
                        if results.iter().all(|r| r.pass) {
                            ExitCode::SUCCESS
                        } else {
                            ExitCode::FAILURE
                        }
                    }
                    Err(e) => {
                        eprintln!("twip diagnose --self-check: {e}");
                        ExitCode::from(2)
                    }
                };
            }
            let log = log.expect("clap requires LOG without --self-check");
            match diagnose(&log, model.as_deref(), json.as_deref(), html.as_deref()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("twip diagnose: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Reproduce { params, json, out } => {
            match reproduce::reproduce(params.as_deref(), json, out.as_deref()) {
                Ok(_) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("twip reproduce: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Bench {
            diagnosis: true,
            seconds,
            runs,
            json,
            ..
        } => {
            match bench::bench_diagnosis(seconds.unwrap_or(60.0), runs.unwrap_or(3), json.as_ref())
            {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("twip bench --diagnosis: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Bench {
            realtime_file,
            lockstep_file,
            seconds,
            runs,
            json,
            ..
        } => match bench::bench(
            &realtime_file,
            &lockstep_file,
            seconds.unwrap_or(30.0),
            runs.unwrap_or(5),
            json.as_ref(),
        ) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("twip bench: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Swap {
            role,
            implementation,
            law,
            set,
            warmup,
            launch,
            json,
        } => {
            quiet_iceoryx();
            let args = introspect::SwapArgs {
                role,
                implementation,
                law,
                set,
                warmup_s: warmup,
                launch,
                json,
            };
            match introspect::swap(&args) {
                Ok(true) => ExitCode::SUCCESS,
                Ok(false) => ExitCode::FAILURE,
                Err(e) => {
                    eprintln!("twip swap: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Ps { launch, json } => {
            quiet_iceoryx();
            cli_result("ps", introspect::ps(launch, json))
        }
        Command::Topics {
            launch,
            window,
            json,
        } => {
            quiet_iceoryx();
            cli_result("topics", introspect::topics_cmd(launch, window, json))
        }
        Command::Echo {
            topic,
            launch,
            count,
            json,
        } => {
            quiet_iceoryx();
            cli_result("echo", introspect::echo(&topic, launch, count, json))
        }
        Command::Hz {
            topic,
            launch,
            window,
            reports,
            json,
        } => {
            quiet_iceoryx();
            cli_result("hz", introspect::hz(&topic, launch, window, reports, json))
        }
        Command::Clean => {
            twip_components::runtime::init_logging();
            let n = stale::clean_dead_launches();
            println!("removed the leftovers of {n} dead twip launch(es)");
            ExitCode::SUCCESS
        }
    }
}

/// iceoryx2 logs only errors, as in the components; and a tool that looks at or changes a
/// running launch runs at a low priority, so that it does not compete with the loop.
fn quiet_iceoryx() {
    twip_components::runtime::init_logging();
    // SAFETY: setpriority on this process only.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
}

fn cli_result(cmd: &str, r: Result<(), String>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("twip {cmd}: {e}");
            ExitCode::from(2)
        }
    }
}

fn simulate(
    file: &std::path::Path,
    effects: Option<&std::path::Path>,
    duration: Option<f64>,
    out: &std::path::Path,
) -> Result<(), String> {
    let mut plan = launcher::resolve(file, duration, Some(Clock::Lockstep), "twipsim_")?;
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

fn diagnose(
    log: &std::path::Path,
    model: Option<&std::path::Path>,
    json: Option<&std::path::Path>,
    html_out: Option<&std::path::Path>,
) -> Result<(), String> {
    use std::io::{IsTerminal, Write};
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let parsed = twip_model::runlog::RunLog::parse(&text, 100)
        .map_err(|e| format!("{}: {e}", log.display()))?;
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
    let options = twip_diagnosis::Options::default();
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
        let page = html::report(&report, &data, &log.display().to_string())?;
        std::fs::write(path, page).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
