//! The teleop's link to a running launch: `twip teleop` (or any program) sends velocity
//! commands on [`topics::TELEOP`], which the launch's real set-point relays while each holds.
//! The keys and the command they set are [`TeleopState`]'s; [`drive_from_keyboard`] reads
//! them from a raw terminal (crossterm) and draws the status line.

use crate::introspect::{join, pick_launch};
use crate::stale::LaunchInfo;
use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use crossterm::terminal;
use iceoryx2::prelude::*;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};
use twip_components::runtime::{Output, outside_output};
use twip_components::setpoint::{TELEOP_KEYS, TeleopAction, TeleopConfig, TeleopKey, TeleopState};
use twip_interfaces::{Role, UNMANAGED_INSTANCE_BASE, VelocityCommand, topics};
use twip_rt::resources::launcher_alive;

/// A sender of velocity commands into one launch.
pub struct TeleopLink {
    out: Output<ipc::Service, VelocityCommand>,
    launcher: u32,
    /// Commands sent.
    pub sent: u64,
    // Kept for the publisher's life (declared last: dropped after it).
    _node: Node<ipc::Service>,
}

impl TeleopLink {
    /// Joins `launch` as a sender from outside it. Its source id is one no launcher gives
    /// (from this process's PID), so the set-point's counts name it.
    pub fn connect(launch: &LaunchInfo) -> Result<TeleopLink, String> {
        let node = join(launch)?;
        let instance = UNMANAGED_INSTANCE_BASE + std::process::id() % UNMANAGED_INSTANCE_BASE;
        let out = outside_output(&node, topics::TELEOP, Role::Setpoint.source_id(instance))
            .map_err(|e| e.to_string())?;
        Ok(TeleopLink {
            out,
            launcher: launch.pid,
            sent: 0,
            _node: node,
        })
    }

    /// Sends the keys' command now.
    pub fn send(&mut self, state: &TeleopState) {
        let mut c = state.command();
        self.out.publish(&mut c);
        self.sent += 1;
    }

    /// Whether the launch still runs.
    pub fn launch_alive(&self) -> bool {
        launcher_alive(self.launcher)
    }
}

/// Raw mode for the life of the value (keys one at a time, unechoed), restored on drop.
struct RawMode;

impl RawMode {
    fn enable() -> Result<RawMode, String> {
        terminal::enable_raw_mode()
            .map_err(|e| format!("putting the terminal in raw mode (to read keys): {e}"))?;
        Ok(RawMode)
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = terminal::disable_raw_mode();
    }
}

fn key_of(code: KeyCode, modifiers: KeyModifiers) -> TeleopKey {
    match code {
        KeyCode::Char('c') if modifiers.contains(KeyModifiers::CONTROL) => TeleopKey::Interrupt,
        KeyCode::Char(c) => TeleopKey::Char(c),
        KeyCode::Up => TeleopKey::Up,
        KeyCode::Down => TeleopKey::Down,
        KeyCode::Left => TeleopKey::Left,
        KeyCode::Right => TeleopKey::Right,
        KeyCode::Esc => TeleopKey::Escape,
        KeyCode::Enter => TeleopKey::Other("Enter"),
        KeyCode::Tab => TeleopKey::Other("Tab"),
        KeyCode::Backspace => TeleopKey::Other("Backspace"),
        KeyCode::F(_) => TeleopKey::Other("a function key"),
        _ => TeleopKey::Other("that key"),
    }
}

/// The status line, redrawn in place.
fn draw(state: &TeleopState, sent: u64, message: &str) {
    let mut out = std::io::stdout();
    let _ = write!(
        out,
        "\r\x1b[2Kforward {:+.3} m/s  yaw rate {:+.2} rad/s  sent {sent}{}{message}",
        state.forward_m_s,
        state.yaw_rate_rad_s,
        if message.is_empty() { "" } else { "  " }
    );
    let _ = out.flush();
}

/// `twip teleop`: reads keys from this process's terminal (raw mode, for the life of the
/// call) and drives the launch `launch` (None: the only one running) until a quit key or the
/// launch's end.
pub fn drive_from_keyboard(launch: Option<u32>, cfg: TeleopConfig) -> Result<(), String> {
    let problems = cfg.problems();
    if !problems.is_empty() {
        return Err(problems.join("; "));
    }
    if !std::io::stdin().is_terminal() {
        return Err(
            "twip teleop reads keys from a terminal, and its input is not one: run it \
                    in a terminal of its own (not in a pipe, a script or the launch's terminal)"
                .into(),
        );
    }
    let launch = pick_launch(launch)?;
    let mut link = TeleopLink::connect(&launch)?;
    let mut state = TeleopState::new(cfg);
    let raw = RawMode::enable()?;
    print!(
        "twip teleop → launch {} ({}): each command holds {} s; the launch relays it with \
         [setpoint] implementation = \"real\"\r\n{TELEOP_KEYS}\r\n",
        launch.pid, launch.launch_file, cfg.valid_for_s
    );
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let mut next = Instant::now();
    let mut message = String::new();
    let ended = loop {
        if Instant::now() >= next {
            if !link.launch_alive() {
                break "the launch ended";
            }
            link.send(&state);
            draw(&state, link.sent, &message);
            next += period;
            // After a stall (a suspended terminal) the next send is now, not a burst.
            next = next.max(Instant::now());
        }
        let wait = next.saturating_duration_since(Instant::now());
        if !event::poll(wait).map_err(|e| format!("reading the terminal: {e}"))? {
            continue;
        }
        let Event::Key(k) = event::read().map_err(|e| format!("reading the terminal: {e}"))? else {
            continue;
        };
        if k.kind != KeyEventKind::Press {
            continue;
        }
        match state.key(key_of(k.code, k.modifiers)) {
            TeleopAction::Quit => {
                state.key(TeleopKey::Char(' '));
                link.send(&state);
                break "quit";
            }
            TeleopAction::Unknown(m) => message = m,
            TeleopAction::Changed | TeleopAction::Stopped => {
                message.clear();
                // At once, not at the next tick: the key's effect is felt within a cycle.
                link.send(&state);
            }
        }
        draw(&state, link.sent, &message);
    };
    drop(raw);
    println!(
        "\ntwip teleop: {ended}; {} commands sent (the robot stops {} s after the last)",
        link.sent, cfg.valid_for_s
    );
    Ok(())
}
