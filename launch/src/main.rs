//! `twip`: the launcher of the two-wheeled balancing robot stack, and the entry point of each
//! built-in component process. This file only dispatches: the command line is `cli.rs`, and
//! each command has its own module.

mod args;
mod bench;
mod calibrate;
mod cli;
mod component;
mod design;
mod diagnose;
mod introspect;
mod reproduce;
mod simulate;
mod transports;

use clap::Parser;
use cli::{CalibrateTarget, Cli, ClockArg, Command};
use std::process::ExitCode;
use twip_components::plan::Clock;

/// Why a command did not succeed: the message printed (prefixed with the command) and the
/// exit code.
pub struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    /// Exit code 2: bad input (arguments, files); nothing was started or changed.
    pub fn bad_input(message: impl Into<String>) -> Failure {
        Failure {
            code: 2,
            message: message.into(),
        }
    }

    /// Exit code 1: the work itself failed.
    pub fn failed(message: impl Into<String>) -> Failure {
        Failure {
            code: 1,
            message: message.into(),
        }
    }
}

/// `Err(message)` of a command becomes a bad-input failure.
fn bad_input(r: Result<(), String>) -> Result<ExitCode, Failure> {
    r.map(|()| ExitCode::SUCCESS).map_err(Failure::bad_input)
}

/// Every twip process counts its allocations: a component reports those of its steady state.
#[global_allocator]
static ALLOCATOR: twip_rt::allocations::CountingAllocator = twip_rt::allocations::CountingAllocator;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let name = cli.command.name();
    match run(cli.command) {
        Ok(code) => code,
        Err(f) => {
            eprintln!("twip {name}: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

fn run(command: Command) -> Result<ExitCode, Failure> {
    match command {
        command @ Command::Launch { .. } => launch_command(command),
        Command::Simulate {
            file,
            effects,
            duration,
            out,
        } => {
            if let Some(p) = &out {
                args::check_output("--out", p).map_err(Failure::bad_input)?;
            }
            bad_input(simulate::simulate(
                &file,
                effects.as_deref(),
                duration,
                out.as_deref(),
            ))
        }
        Command::Calibrate {
            what: CalibrateTarget::Sensors,
            file,
            seconds,
            out,
            force,
            launch,
        } => {
            args::check_output("--out", &out).map_err(Failure::bad_input)?;
            bad_input(calibrate::sensors(&file, seconds, &out, force, launch))
        }
        Command::Check { file } => {
            let plan =
                twip_components::plan::Plan::resolve(&file, &Default::default(), "twipcheck_")
                    .map_err(|e| Failure::bad_input(e.to_string()))?;
            println!(
                "{}",
                serde_json::to_string_pretty(&plan).expect("plans serialise")
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Component {
            role,
            plan,
            instance,
        } => component::run(&role, &plan, instance),
        Command::Design { file, law, json } => {
            bad_input(design::design(file.as_deref(), law.as_deref(), json))
        }
        command @ Command::Diagnose { .. } => diagnose_command(command),
        Command::Reproduce { params, json, out } => {
            bad_input(reproduce::reproduce(params.as_deref(), json, out.as_deref()).map(|_| ()))
        }
        command @ Command::Bench { .. } => bench_command(command),
        Command::BenchHop { config } => {
            let config: twip_bench::hop::HopConfig = serde_json::from_str(&config)
                .map_err(|e| Failure::bad_input(format!("bench-hop --config: {e}")))?;
            let result = twip_bench::hop::run(&config, &mut |endpoint| {
                use std::io::Write;
                let mut out = std::io::stdout().lock();
                let _ = writeln!(
                    out,
                    "ready {}",
                    serde_json::to_string(endpoint).expect("an endpoint serialises")
                );
                let _ = out.flush();
            })
            .map_err(Failure::failed)?;
            println!(
                "{}",
                serde_json::to_string(&result).expect("a result serialises")
            );
            Ok(ExitCode::SUCCESS)
        }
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
            match introspect::swap(&args).map_err(Failure::bad_input)? {
                true => Ok(ExitCode::SUCCESS),
                false => Ok(ExitCode::FAILURE),
            }
        }
        Command::Teleop(a) => {
            quiet_iceoryx();
            bad_input(twip_launcher::teleop::drive_from_keyboard(
                a.launch,
                a.config(),
            ))
        }
        Command::Ps { launch, json } => {
            quiet_iceoryx();
            bad_input(introspect::ps(launch, json))
        }
        Command::Topics {
            launch,
            window,
            json,
        } => {
            quiet_iceoryx();
            bad_input(introspect::topics_cmd(launch, window, json))
        }
        Command::Echo {
            topic,
            launch,
            count,
            json,
        } => {
            quiet_iceoryx();
            bad_input(introspect::echo(&topic, launch, count, json))
        }
        Command::Hz {
            topic,
            launch,
            window,
            reports,
            json,
        } => {
            quiet_iceoryx();
            bad_input(introspect::hz(&topic, launch, window, reports, json))
        }
        Command::Clean => {
            twip_components::runtime::init_logging();
            let n = twip_launcher::stale::clean_dead_launches();
            let scratch = twip_launcher::stale::clean_scratch_leftovers();
            println!(
                "removed the leftovers of {n} dead twip launch(es) and {scratch} scratch folder(s) of killed benches, tests and older versions"
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Help { command } => help(command.as_deref()),
    }
}

/// `twip launch`: runs a launch file, prints its summary, exits with its code.
fn launch_command(command: Command) -> Result<ExitCode, Failure> {
    let Command::Launch {
        file,
        duration,
        clock,
        summary_json,
        path_svg,
        effects,
        record,
        quiet,
    } = command
    else {
        unreachable!("launch_command is called with its own command")
    };
    if quiet && std::env::var_os("RUST_LOG").is_none() {
        // Quiet means warnings and errors only, from the launcher and (inherited) from
        // every component it starts.
        // SAFETY: no other thread runs yet; nothing reads the environment concurrently.
        unsafe { std::env::set_var("RUST_LOG", "warn") };
    }
    // Outputs first: a run of minutes must not end in a summary it cannot write.
    for (flag, path) in [
        ("--summary-json", &summary_json),
        ("--record", &record),
        ("--path-svg", &path_svg),
    ] {
        if let Some(p) = path {
            args::check_output(flag, p).map_err(Failure::bad_input)?;
        }
    }
    twip_components::runtime::init_logging();
    let clock = clock.map(|c| match c {
        ClockArg::Realtime => Clock::Realtime,
        ClockArg::Lockstep => Clock::Lockstep,
    });
    let opts = twip_launcher::Options {
        duration,
        effects,
        record,
        clock,
        quiet,
        component_exe: None,
    };
    let summary = twip_launcher::launch(&file, &opts).map_err(|e| {
        if e.is_bad_input() {
            Failure::bad_input(e.to_string())
        } else {
            Failure::failed(e.to_string())
        }
    })?;
    summary.print();
    if let Some(path) = &summary_json {
        let json = serde_json::to_string_pretty(&summary).expect("summaries serialise");
        std::fs::write(path, json + "\n").map_err(|e| {
            Failure::failed(format!("writing the summary to {}: {e}", path.display()))
        })?;
    }
    if let Some(path) = &path_svg {
        write_top_view(path, &summary).map_err(Failure::failed)?;
        println!("  path      top view → {}", path.display());
    }
    Ok(ExitCode::from(summary.exit_code))
}

/// `--path-svg`: the run's top view, or why there is none.
fn write_top_view(
    path: &std::path::Path,
    s: &twip_launcher::summary::Summary,
) -> Result<(), String> {
    let Some(driven) = &s.path else {
        return Err(format!(
            "--path-svg {}: this run has no path to draw (a launch with [setpoint] on the \
             simulated plant has one)",
            path.display()
        ));
    };
    let title = match s.tracking.as_ref().and_then(|t| t.end.as_ref()) {
        Some(e) => format!(
            "{}: ended {:.3} m from its start, heading {:+.3} rad",
            s.launch_file, e.distance_from_start_m, e.heading_rad
        ),
        None => s.launch_file.clone(),
    };
    twip_figures::drive::write_svg(
        path,
        &twip_figures::drive::TopView {
            title: &title,
            planned: s.planned_path_m.as_deref().unwrap_or(&[]),
            driven: &driven.path_m,
        },
    )
}

/// `twip diagnose`: a log's diagnosis, or the self-checks.
fn diagnose_command(command: Command) -> Result<ExitCode, Failure> {
    let Command::Diagnose {
        log,
        self_check,
        drive_cases,
        drive,
        given,
        seed,
        duration,
        case,
        generator,
        logs,
        keep_disturbances,
        model,
        columns,
        json,
        html,
    } = command
    else {
        unreachable!("diagnose_command is called with its own command")
    };
    for (flag, path) in [("--json", &json), ("--html", &html)] {
        if let Some(p) = path {
            args::check_output(flag, p).map_err(Failure::bad_input)?;
        }
    }
    if !self_check {
        let stray: Vec<&str> = [
            ("--seed", seed.is_some()),
            ("--duration", duration.is_some()),
            ("--case", case.is_some()),
            ("--generator", generator.is_some()),
            ("--logs", logs.is_some()),
        ]
        .iter()
        .filter(|(_, given)| *given)
        .map(|(flag, _)| *flag)
        .collect();
        if !stray.is_empty() {
            return Err(Failure::bad_input(format!(
                "{}: only with --self-check (a log's diagnosis has no seed or case, and its \
                     length is the log's)",
                stray.join(", ")
            )));
        }
    } else if drive_cases {
        if generator.is_some() || keep_disturbances {
            return Err(Failure::bad_input(
                    "--generator and --keep-disturbances are not for --drive-cases (its truth logs come from twip-truthgen's drive generator, without pushes)".to_string(),
                ));
        }
        return diagnose::drive_self_check(
            seed.unwrap_or(1),
            duration.unwrap_or(20.0),
            case.as_deref(),
            logs.as_deref(),
            json.as_deref(),
        );
    } else {
        use twip_selfcheck::balancing::Generator;
        let generators: &[Generator] = match generator.unwrap_or(cli::GeneratorArg::Both) {
            cli::GeneratorArg::Simulator => &[Generator::Simulator],
            cli::GeneratorArg::Independent => &[Generator::Independent],
            cli::GeneratorArg::Both => &Generator::ALL,
        };
        return diagnose::self_check(
            seed.unwrap_or(1),
            duration.unwrap_or(20.0),
            case.as_deref(),
            generators,
            logs.as_deref(),
            keep_disturbances,
            json.as_deref(),
        );
    }
    let log = log.expect("clap requires LOG without --self-check");
    bad_input(diagnose::diagnose(&diagnose::LogDiagnosis {
        log: &log,
        model: model.as_deref(),
        columns: columns.as_deref(),
        drive: drive.as_deref(),
        given: given.as_deref(),
        json: json.as_deref(),
        html: html.as_deref(),
        keep_disturbances,
    }))
}

/// `twip bench`: which benchmark the flags choose.
fn bench_command(command: Command) -> Result<ExitCode, Failure> {
    match command {
        Command::Bench {
            svg: Some(_),
            transport: None,
            estimators: false,
            ..
        } => Err(Failure::bad_input(String::from(
            "--svg: only with --transport or --estimators (the other benchmarks draw no figure)",
        ))),
        Command::Bench {
            diagnosis: true,
            seconds,
            runs,
            json,
            ..
        } => {
            let (seconds, runs) = (seconds.unwrap_or(60.0), runs.unwrap_or(3));
            bench::check_args(seconds, runs, json.as_ref()).map_err(Failure::bad_input)?;
            bench::bench_diagnosis(seconds, runs, json.as_ref())
                .map(|()| ExitCode::SUCCESS)
                .map_err(Failure::failed)
        }
        Command::Bench {
            estimators: true,
            seconds,
            runs,
            json,
            svg,
            ..
        } => {
            let (seconds, runs) = (seconds.unwrap_or(20.0), runs.unwrap_or(3));
            bench::check_args(seconds, runs, json.as_ref()).map_err(Failure::bad_input)?;
            if let Some(p) = &svg {
                args::check_output("--svg", p).map_err(Failure::bad_input)?;
            }
            if seconds < 6.0 {
                return Err(Failure::bad_input(format!(
                    "--seconds: the bias error is read at 5 s: at least 6 s, got {seconds}"
                )));
            }
            bench::bench_estimators(seconds, runs, json.as_ref(), svg.as_ref())
                .map(|()| ExitCode::SUCCESS)
                .map_err(Failure::failed)
        }
        Command::Bench {
            realtime_file,
            transport: Some(list),
            seconds,
            payloads,
            spin_us,
            json,
            svg,
            chains_only,
            ..
        } => {
            let mut args = transports::TransportArgs::parse(
                &realtime_file,
                &list,
                seconds.unwrap_or(10.0),
                &payloads,
                spin_us,
                json,
                svg,
            )
            .map_err(Failure::bad_input)?;
            args.bench.chains_only = chains_only;
            transports::bench_transports(&args)
                .map(|()| ExitCode::SUCCESS)
                .map_err(Failure::failed)
        }
        Command::Bench {
            realtime_file,
            lockstep_file,
            seconds,
            runs,
            json,
            ..
        } => {
            for f in [&realtime_file, &lockstep_file] {
                if !f.is_file() {
                    return Err(Failure::bad_input(format!(
                        "{}: no such launch file",
                        f.display()
                    )));
                }
            }
            let (seconds, runs) = (seconds.unwrap_or(30.0), runs.unwrap_or(5));
            bench::check_args(seconds, runs, json.as_ref()).map_err(Failure::bad_input)?;
            bench::bench(&realtime_file, &lockstep_file, seconds, runs, json.as_ref())
                .map(|()| ExitCode::SUCCESS)
                .map_err(Failure::failed)
        }
        _ => unreachable!("bench_command is called with a bench command"),
    }
}

/// `twip help [COMMAND]`.
fn help(command: Option<&str>) -> Result<ExitCode, Failure> {
    use clap::CommandFactory;
    let mut cli = Cli::command();
    cli.build();
    let names: Vec<String> = cli
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    let target = match command {
        None => &mut cli,
        Some(name) => cli.find_subcommand_mut(name).ok_or_else(|| {
            Failure::bad_input(format!(
                "unknown command `{name}`; the commands are {}",
                names.join(", ")
            ))
        })?,
    };
    target
        .print_long_help()
        .map_err(|e| Failure::failed(e.to_string()))?;
    Ok(ExitCode::SUCCESS)
}

/// iceoryx2 logs only errors, as in the components; and a tool that looks at or changes a
/// running launch runs at a low priority, so that it does not compete with the loop.
fn quiet_iceoryx() {
    twip_components::runtime::init_logging();
    // SAFETY: setpriority on this process only.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
}
