//! The `twip` command line: every command, its options and their help text.

use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "twip",
    version,
    // Our own `help` command, so that `twip help --help` works like every other command's.
    disable_help_subcommand = true,
    about = "Two-wheeled balancing robot over iceoryx2 shared memory",
    long_about = "Runs the balancing loop of Bageant's MIT thesis as independent processes \
(sensor acquisition, Kalman filter, control law, motor output, and on a desktop a plant \
simulator) that exchange fixed-size samples over iceoryx2 shared memory.\n\n\
Start here:  twip launch            (the desktop robot, launch/desktop.toml, until Ctrl-C)\n\
             twip launch --duration 10 --clock lockstep"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// What `twip calibrate` calibrates.
#[derive(Clone, Copy, ValueEnum)]
pub enum CalibrateTarget {
    /// The IMU's neutral voltages and noise, the robot held still and upright.
    Sensors,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ClockArg {
    Realtime,
    Lockstep,
}

/// Where the self-check's truth logs come from.
#[derive(Clone, Copy, ValueEnum)]
pub enum GeneratorArg {
    /// The project's simulator (launch/identification.toml), with pushes on the body.
    Simulator,
    /// twip-truthgen: the robot written again without the simulator's code.
    Independent,
    /// Both, one table each.
    Both,
}

/// `twip teleop`'s options.
#[derive(clap::Args)]
pub struct TeleopArgs {
    /// The launch (its launcher's PID, see `twip ps`); default: the only one running.
    #[arg(allow_negative_numbers = true, long, value_name = "PID")]
    pub launch: Option<u32>,
    /// Forward speed added or taken by one key press, m/s.
    #[arg(
        allow_negative_numbers = true,
        long,
        value_name = "M/S",
        default_value_t = 0.02
    )]
    pub speed_step: f64,
    /// Yaw rate added or taken by one key press, rad/s.
    #[arg(
        allow_negative_numbers = true,
        long,
        value_name = "RAD/S",
        default_value_t = 0.2
    )]
    pub yaw_step: f64,
    /// The largest forward speed either way, m/s.
    #[arg(
        allow_negative_numbers = true,
        long,
        value_name = "M/S",
        default_value_t = 0.5
    )]
    pub max_speed: f64,
    /// The largest yaw rate either way, rad/s.
    #[arg(
        allow_negative_numbers = true,
        long,
        value_name = "RAD/S",
        default_value_t = 2.0
    )]
    pub max_yaw_rate: f64,
    /// How long each command holds, s: the robot stops this long after the last one.
    #[arg(
        allow_negative_numbers = true,
        long,
        value_name = "SECONDS",
        default_value_t = 0.5
    )]
    pub valid_for: f64,
    /// Commands sent per second.
    #[arg(
        allow_negative_numbers = true,
        long,
        value_name = "HZ",
        default_value_t = 20.0
    )]
    pub rate: f64,
}

impl TeleopArgs {
    pub fn config(&self) -> twip_components::setpoint::TeleopConfig {
        twip_components::setpoint::TeleopConfig {
            speed_step_m_s: self.speed_step,
            yaw_step_rad_s: self.yaw_step,
            max_speed_m_s: self.max_speed,
            max_yaw_rate_rad_s: self.max_yaw_rate,
            valid_for_s: self.valid_for,
            rate_hz: self.rate,
        }
    }
}

#[derive(Subcommand)]
pub enum Command {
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
        #[arg(allow_negative_numbers = true, long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// Override run.clock.
        #[arg(long, value_enum)]
        clock: Option<ClockArg>,
        /// Also write the summary as JSON to this file.
        #[arg(long, value_name = "PATH")]
        summary_json: Option<PathBuf>,
        /// A driving run: draw its top view to this SVG, the path the scripted set-point
        /// planned against the one the simulated robot drove.
        #[arg(long, value_name = "SVG")]
        path_svg: Option<PathBuf>,
        /// Simulate unmodelled effects (backlash, friction, delay, …) from this TOML file in the
        /// plant and sensor (see docs/diagnosis.md, "Effects files").
        #[arg(long, value_name = "FILE")]
        effects: Option<PathBuf>,
        /// Record every control cycle to this CSV run log (adds the recorder role).
        #[arg(long, value_name = "PATH")]
        record: Option<PathBuf>,
        /// No live status line, and only warnings and errors logged (the components' too;
        /// RUST_LOG, when set, decides instead).
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run a launch headless in lockstep, in one process, with unmodelled effects from an
    /// effects file, and write the run log (CSV). The same role implementations as
    /// `twip launch`, in the pipeline's order; a 60 s log takes well under a second.
    Simulate {
        /// Launch file (needs run.duration_s or --duration).
        file: PathBuf,
        /// Effects the simulated robot has (TOML; see docs/diagnosis.md, "Effects files").
        #[arg(long, value_name = "FILE")]
        effects: Option<PathBuf>,
        /// Simulated seconds (overrides run.duration_s).
        #[arg(allow_negative_numbers = true, long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// The run log to write (replaced if it exists). Without --out: `run.csv`, which must
        /// not exist yet.
        #[arg(long, value_name = "PATH")]
        out: Option<PathBuf>,
    },
    /// Calibrate the robot's sensors: `twip calibrate sensors LAUNCH --out PARAMS`. Hold the
    /// robot upright and still (wheels off the ground or braked) while it reads the IMU of
    /// the launch file's [sensor.iio] and the encoders of [sensor.encoders] at the control
    /// rate; the moments it moved (a mean or spread off the typical 100 ms window's, a wheel
    /// turning, a faulty reading) are left out. Writes the launch file's parameter file (or
    /// the built-in one) with the neutral voltages (gyro_neutral_v, accel_x_neutral_v,
    /// accel_y_at_rest_v) and the noise (gyro_noise_v, accel_noise_v) measured, every other
    /// line as it was; name it in the launch file's `[run] params`. A launch file whose
    /// devices are under "$RUN_DIR" (launch/hardware_emulated.toml) is calibrated against a
    /// running launch of it: its devices exist only while it runs.
    Calibrate {
        /// What to calibrate.
        what: CalibrateTarget,
        /// Launch file with the real sensor's wiring (e.g. launch/hardware.toml).
        file: PathBuf,
        /// Seconds of readings.
        #[arg(
            allow_negative_numbers = true,
            long,
            default_value_t = 5.0,
            value_name = "SECONDS"
        )]
        seconds: f64,
        /// The parameter file to write (must not exist, unless --force).
        #[arg(long, value_name = "PATH")]
        out: PathBuf,
        /// Replace --out if it exists.
        #[arg(long)]
        force: bool,
        /// With devices under "$RUN_DIR": the running launch to read them from (the
        /// launcher's PID, from `twip ps`), when more than one runs the file.
        #[arg(long, value_name = "PID")]
        launch: Option<u32>,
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
    /// thesis's value, ours, whether they agree, the evidence), and with --out write its
    /// figures as SVG: root loci, Bode plots, pulse responses and control efforts, the
    /// pole-zero map with state feedback (5-1) and the motor's torque-speed line (6-1).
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
    /// effect of the library explains it (fitted, ranked, accepted when significant), which
    /// values of the parameter file are off (body mass, centre-of-mass distance, the
    /// accelerometer's height, the gyro's scale: reported apart from the effects), and how
    /// far the gap shrinks. Markdown on stdout; a progress bar on stderr while fitting.
    Diagnose {
        /// Run log (CSV; see docs/diagnosis.md, "Run logs"). Not with --self-check.
        #[arg(required_unless_present = "self_check", conflicts_with = "self_check")]
        log: Option<PathBuf>,
        /// Check the diagnosis itself: truth logs with each effect of the library at a random
        /// realistic size (seeded), two at once, none, one outside the library, and a
        /// parameter file that is off (one value of four at a time), each
        /// diagnosed without its effects file; prints a pass/fail table. Exit code 1 if any
        /// case fails.
        #[arg(long)]
        self_check: bool,
        /// Self-check the drive diagnosis instead: truth logs of the EMPS drive
        /// (launch/drives/emps.toml) from twip-truthgen's independent drive generator, each
        /// effect of the drive library withheld in turn (and Coulomb friction with an offset,
        /// the EMPS-like triple, Coulomb with a static part, none, a wrong inertia or gain),
        /// then the simulated robot's wheels on a stand. Only with --self-check.
        #[arg(long, requires = "self_check")]
        drive_cases: bool,
        /// Self-check: seed of the effect sizes [default: 1].
        #[arg(allow_negative_numbers = true, long)]
        seed: Option<u64>,
        /// Self-check: seconds of each truth log [default: 20].
        #[arg(allow_negative_numbers = true, long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// Self-check: run only this case (null, back_emf, input_delay, …).
        #[arg(long)]
        case: Option<String>,
        /// Self-check: where the truth logs come from [default: both].
        #[arg(long, value_enum)]
        generator: Option<GeneratorArg>,
        /// Self-check: also write each truth log into this folder as
        /// GENERATOR_CASE.csv (to diagnose one by hand).
        #[arg(long, value_name = "DIR")]
        logs: Option<PathBuf>,
        /// The nominal model's parameter file (default: the project's, as the thesis designed
        /// it: no back-EMF). A file with a `[drive]` table (see `launch/drives/emps.toml`)
        /// diagnoses a single-axis drive log instead (columns t, voltage, position; see
        /// docs/drives.md). Not with --self-check.
        #[arg(long, value_name = "PARAMS", conflicts_with = "self_check")]
        model: Option<PathBuf>,
        /// Another logger's file: which column is which, and its factor to SI units, as
        /// NAME=COLUMN or NAME=COLUMN*FACTOR pairs (`t=time_ms*0.001,voltage=u,position=qm`);
        /// a file without a header row names its columns by position, #1 the first
        /// (`t=#1*0.001,voltage=#6,tilt=#3,tilt_rate=#5,encoder_angle=#2`). Lines starting
        /// with `%` are comments; a whitespace-separated file is read too. NAME: a run log's
        /// columns (t, voltage, tilt, tilt_rate, encoder_angle, torque_cmd, battery_voltage),
        /// or a drive log's (t, voltage, position, reference) with a drive parameter file.
        #[arg(long, value_name = "MAP", conflicts_with = "self_check")]
        columns: Option<String>,
        /// A balancing log's diagnosis starting from a drive report's findings (the JSON of
        /// `twip diagnose WHEELS.csv --model DRIVE.toml --json PATH`): its effects are part of
        /// the nominal model and no longer candidates, so what remains is what balancing adds.
        #[arg(long, value_name = "DRIVE_REPORT", conflicts_with = "self_check")]
        drive: Option<PathBuf>,
        /// Cross-run validation: the model another run's diagnosis found (its report's JSON,
        /// `--json`, against the same parameter file: its physical values, accepted effects
        /// and corrections) applied to this log, and how much of this log's gap it removes.
        /// A real effect carries over between runs of a robot; a stand-in fitted to one
        /// run's quirks does not.
        #[arg(long, value_name = "REPORT", conflicts_with = "self_check")]
        given: Option<PathBuf>,
        /// Keep the windows that overlap a disturbance (a push, a bump) in the fit and the
        /// tests; they are still found and listed. By default they are left out.
        #[arg(long)]
        keep_disturbances: bool,
        /// Also write the report as JSON.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
        /// Also write a self-contained HTML report with SVG figures (a drive log's: the losses
        /// against velocity, the error over time, the worst windows). Not with --self-check.
        #[arg(long, value_name = "PATH", conflicts_with = "self_check")]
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
        #[arg(allow_negative_numbers = true, long)]
        instance: Option<u32>,
    },
    /// Measure the pipeline on this machine: sensor→motor latency percentiles in realtime,
    /// lockstep speed as a multiple of real time, and the machine's own wake-up jitter (a
    /// bare thread on the loop's schedule, 5 s alone before the run and again beside it).
    Bench {
        /// Launch file of the realtime measurement.
        #[arg(long, default_value = "launch/desktop.toml")]
        realtime_file: PathBuf,
        /// Launch file of the lockstep measurement (its duration is used).
        #[arg(long, default_value = "launch/lockstep.toml")]
        lockstep_file: PathBuf,
        /// Seconds of the realtime run [default: 30]; with --diagnosis, of each log [default: 60].
        #[arg(allow_negative_numbers = true, long)]
        seconds: Option<f64>,
        /// Number of lockstep runs [default: 5]; with --diagnosis, runs per log [default: 3].
        #[arg(allow_negative_numbers = true, long)]
        runs: Option<usize>,
        /// Benchmark the diagnosis instead: the time `twip diagnose` takes on five logs (of
        /// the simulator: a null log, back-EMF, back-EMF with an input delay, backlash; of the
        /// independent generator: back-EMF with pushes) and what it identified.
        #[arg(long)]
        diagnosis: bool,
        /// Benchmark the state estimators instead: RMS tilt and tilt-rate error against the
        /// truth through pushes, for the raw accelerometer and every estimator, on the
        /// simulator and on the independent generator, without and with a gyro bias;
        /// --seconds per trial [default: 20], --runs seeds [default: 3].
        #[arg(long, conflicts_with_all = ["diagnosis", "transport", "lockstep_file", "realtime_file"])]
        estimators: bool,
        /// Compare transports instead of the lockstep runs: twip's realtime pipeline, then
        /// the same four stages as a bare chain of processes (twip's payload sizes and wake
        /// pattern, no twip harness) over each transport named (iox2-event, iox2-poll, unix,
        /// udp; comma-separated, or all), then one hop of each over the payload sweep.
        /// Seconds per run [default: 10].
        #[arg(long, value_name = "LIST", conflicts_with_all = ["diagnosis", "runs", "lockstep_file"])]
        transport: Option<String>,
        /// Payload sizes of the sweep (B, or with K/M: KiB/MiB), comma-separated; `none` skips
        /// it. Only with --transport.
        #[arg(
            long,
            value_name = "LIST",
            default_value = "64,1K,16K,32K,64K,256K,1M,4M",
            requires = "transport"
        )]
        payloads: String,
        /// iox2-poll: how long each receiver spins on its input before it blocks, µs (the
        /// default, one period at 1 kHz, makes it a pure busy-poll).
        #[arg(
            long,
            value_name = "MICROSECONDS",
            default_value_t = 1000,
            requires = "transport"
        )]
        spin_us: u64,
        /// With --transport: also draw the latency distributions and the payload sweep (SVG);
        /// with --estimators: every estimator's tilt error over time (SVG).
        #[arg(long, value_name = "PATH")]
        svg: Option<PathBuf>,
        /// With --transport: only the bare chains and the sweep, not twip's own pipeline.
        #[arg(long, requires = "transport")]
        chains_only: bool,
        /// Also write the figures as JSON.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
    },
    /// One stage process of `twip bench --transport` (started by it; its configuration is
    /// JSON).
    #[command(hide = true)]
    BenchHop {
        #[arg(long)]
        config: String,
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
        #[arg(
            allow_negative_numbers = true,
            long,
            value_name = "SECONDS",
            default_value_t = 0.1
        )]
        warmup: f64,
        /// The launch (its launcher's PID, see `twip ps`); default: the only one running.
        #[arg(allow_negative_numbers = true, long, value_name = "PID")]
        launch: Option<u32>,
        /// Print the launcher's reply as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Drive a running launch from the keyboard: w/↑ faster, s/↓ slower (and back), a/← and
    /// d/→ turn, space stop, q (or Esc, Ctrl-C) quit.
    ///
    /// Sends a velocity command `--rate` times a second, each holding `--valid-for` seconds:
    /// when the teleop quits, freezes or loses the launch, the robot stops and keeps
    /// balancing (the dead-man rule; the summary says when). The launch must relay it:
    /// `[setpoint] implementation = "real"` (launch/teleop.toml), or swap a running one to it:
    /// `twip swap setpoint --impl real --set 'script=[]'`. A key steps the command (terminals send presses,
    /// not releases); the controller drives at most at its own top speed.
    ///
    /// Example: in one terminal
    ///
    ///   twip launch launch/teleop.toml
    ///
    /// and in another
    ///
    ///   twip teleop
    Teleop(TeleopArgs),
    /// List running launches and their components: role, instance, implementation, PID,
    /// state, active or standby, rate, missed deadlines, restarts, intruders.
    Ps {
        #[arg(allow_negative_numbers = true, long, value_name = "PID")]
        launch: Option<u32>,
        #[arg(long)]
        json: bool,
    },
    /// List the topics of a running launch: service, payload type and size, publishers,
    /// subscribers, rate (measured over --window).
    Topics {
        #[arg(allow_negative_numbers = true, long, value_name = "PID")]
        launch: Option<u32>,
        /// Seconds over which rates are counted.
        #[arg(
            allow_negative_numbers = true,
            long,
            value_name = "SECONDS",
            default_value_t = 1.0
        )]
        window: f64,
        #[arg(long)]
        json: bool,
    },
    /// Print the samples of a topic, decoded in physical units (the units are in the field
    /// names), until Ctrl-C or --count. Every publisher's samples are shown, with their source.
    Echo {
        /// A topic name, e.g. twip/control/torque (see `twip topics`).
        topic: String,
        #[arg(allow_negative_numbers = true, long, value_name = "PID")]
        launch: Option<u32>,
        /// Stop after this many samples.
        #[arg(allow_negative_numbers = true, long, short = 'n')]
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
        #[arg(allow_negative_numbers = true, long, value_name = "PID")]
        launch: Option<u32>,
        #[arg(
            allow_negative_numbers = true,
            long,
            value_name = "SECONDS",
            default_value_t = 1.0
        )]
        window: f64,
        /// Stop after this many reports.
        #[arg(allow_negative_numbers = true, long)]
        reports: Option<u64>,
        #[arg(long)]
        json: bool,
    },
    /// Remove iceoryx2 resources and run directories left behind by twip launches whose
    /// launcher has died, and the scratch folders of killed benches and tests (and the fixed
    /// /tmp/twip-emulated-robot of older versions) in the temporary directory.
    Clean,
    /// Print the help of twip, or of one command (the same as `twip COMMAND --help`).
    Help {
        /// The command, e.g. launch.
        command: Option<String>,
    },
}

impl Command {
    /// How error messages name the command: `twip NAME: …`.
    pub fn name(&self) -> String {
        match self {
            Command::Launch { .. } => "launch".into(),
            Command::Simulate { .. } => "simulate".into(),
            Command::Check { .. } => "check".into(),
            Command::Calibrate { .. } => "calibrate sensors".into(),
            Command::Design { .. } => "design".into(),
            Command::Reproduce { .. } => "reproduce".into(),
            Command::Diagnose {
                self_check: true, ..
            } => "diagnose --self-check".into(),
            Command::Diagnose { .. } => "diagnose".into(),
            Command::Component { role, .. } => match twip_interfaces::Role::from_name(role) {
                Some(r) => format!("component {}", r.name()),
                None => "component".into(),
            },
            Command::Bench {
                diagnosis: true, ..
            } => "bench --diagnosis".into(),
            Command::Bench {
                estimators: true, ..
            } => "bench --estimators".into(),
            Command::Bench {
                transport: Some(_), ..
            } => "bench --transport".into(),
            Command::Bench { .. } => "bench".into(),
            Command::BenchHop { .. } => "bench-hop".into(),
            Command::Swap { .. } => "swap".into(),
            Command::Ps { .. } => "ps".into(),
            Command::Teleop(_) => "teleop".into(),
            Command::Topics { .. } => "topics".into(),
            Command::Echo { .. } => "echo".into(),
            Command::Hz { .. } => "hz".into(),
            Command::Clean => "clean".into(),
            Command::Help { .. } => "help".into(),
        }
    }
}
