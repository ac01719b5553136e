//! The summary's driving part: how the robot followed its set-points and where it went.

use super::Summary;
use serde::{Deserialize, Serialize};
use twip_components::controller::DriveFigures;
use twip_components::plant::TurningReport;
use twip_components::runtime::FinalReport;

/// How a driving run went, in the figures issue 30's benchmark asks for (the estimate's
/// errors against the controller's shaped reference; where the plant went).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DriveTracking {
    pub rms_speed_error_m_s: Option<f64>,
    pub rms_yaw_rate_error_rad_s: Option<f64>,
    pub max_heading_error_rad: f64,
    /// From the first dead-man stop until the robot stood still, s.
    pub standstill_after_deadman_s: Option<f64>,
    /// Where a turning plant ended (none on the robot, or a planar plant).
    pub end: Option<PathEnd>,
    /// Going straight, Δτ/τ: the torque difference the heading loop needed (positive: the
    /// right wheel needed more); none before a second of straight driving.
    #[serde(default)]
    pub twin_imbalance: Option<f64>,
}

/// Where the robot ended over the ground.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PathEnd {
    pub position_m: [f64; 2],
    pub heading_rad: f64,
    pub distance_from_start_m: f64,
}

impl DriveTracking {
    pub fn of(d: &DriveFigures, path: Option<&TurningReport>) -> Self {
        DriveTracking {
            rms_speed_error_m_s: d.rms_speed_error_m_s(),
            rms_yaw_rate_error_rad_s: d.rms_yaw_rate_error_rad_s(),
            max_heading_error_rad: d.max_heading_error_rad,
            standstill_after_deadman_s: d.standstill_after_deadman_s,
            twin_imbalance: d.twin_imbalance(),
            end: path.map(|p| PathEnd {
                position_m: p.final_position_m,
                heading_rad: p.final_heading_rad,
                distance_from_start_m: p.distance_from_start_m(),
            }),
        }
    }
}

/// The driving figures of a run: the controllers' (merged), how they tracked, the path
/// driven and the path planned.
pub(super) type Figures = (
    Option<DriveFigures>,
    Option<DriveTracking>,
    Option<TurningReport>,
    Option<Vec<[f64; 2]>>,
);

pub(super) fn figures<'a>(
    plan: &twip_components::plan::Plan,
    plant: Option<&twip_components::plant::PlantReport>,
    controllers: impl Iterator<Item = &'a FinalReport>,
) -> Figures {
    let drive = drive_figures(controllers);
    let path = plant.and_then(|p| p.turning.clone());
    let tracking = drive.as_ref().map(|d| DriveTracking::of(d, path.as_ref()));
    (drive, tracking, path, planned_path(plan, plant))
}

/// The path a scripted set-point plans, from where the plant's path starts, over the time
/// the plant ran (none for the relay: the keyboard plans nothing ahead).
fn planned_path(
    plan: &twip_components::plan::Plan,
    plant: Option<&twip_components::plant::PlantReport>,
) -> Option<Vec<[f64; 2]>> {
    use twip_components::plan::Implementation;
    let p = plant?;
    let path = p.turning.as_ref()?;
    // A [[swap]] of the set-point changes the plan part way: no one script to draw.
    let swapped = plan
        .launch
        .swap
        .iter()
        .any(|w| w.role == twip_interfaces::Role::Setpoint);
    if plan.launch.setpoint.implementation != Implementation::Mock || swapped {
        return None;
    }
    let script = twip_components::setpoint::ScriptedPath::new(&plan.launch.setpoint);
    Some(script.planned(
        path.start_position_m,
        p.sim_time_s,
        twip_components::plant::PATH_EVERY_S,
    ))
}

impl Summary {
    /// The drive and tracking lines.
    pub(super) fn print_drive(&self) {
        if let Some(d) = &self.drive {
            let stops = match (d.deadman_stops, d.first_deadman_stop_s) {
                (0, _) => "no dead-man stop".to_string(),
                (n, Some(t)) => format!(
                    "dead-man stops {n} (the first at {t:.2} s: the set-point went stale, the robot stopped)"
                ),
                (n, None) => format!("dead-man stops {n}"),
            };
            let at = match (&self.tracking, self.final_position_m) {
                (Some(DriveTracking { end: Some(e), .. }), _) => format!(
                    "ended at ({:.3}, {:.3}) m, {:.3} m from its start, heading {:+.3} rad; ",
                    e.position_m[0], e.position_m[1], e.distance_from_start_m, e.heading_rad
                ),
                (_, Some(x)) => format!("ended {x:.3} m from its start, "),
                _ => String::new(),
            };
            let outside = self
                .setpoint
                .filter(|s| s.received_from_outside > 0 || s.link_losses > 0)
                .map(|s| {
                    format!(
                        "; from outside the launch {} commands, link lost {} time{}",
                        s.received_from_outside,
                        s.link_losses,
                        if s.link_losses == 1 { "" } else { "s" },
                    )
                })
                .unwrap_or_default();
            let refused = match d.refused_commands {
                0 => String::new(),
                n => format!(
                    "; set-point refused {n} time{} (faulty, not finite or out of range: the robot stopped)",
                    if n == 1 { "" } else { "s" }
                ),
            };
            println!(
                "  drive     {at}reference up to {:.3} m/s, {:.2} rad/s; {stops}{refused}{outside}",
                d.max_reference_speed_m_s, d.max_reference_yaw_rate_rad_s
            );
            if let Some(t) = &self.tracking {
                let opt = |v: Option<f64>, unit: &str| {
                    v.map(|v| format!("{v:.4} {unit}"))
                        .unwrap_or_else(|| "n/a".into())
                };
                let standstill = t
                    .standstill_after_deadman_s
                    .map(|s| format!("; standing still {s:.2} s after the dead-man stop"))
                    .unwrap_or_default();
                println!(
                    "  tracking  RMS error against the shaped reference: speed {}, yaw rate {}; heading at most {:.4} rad off{standstill}",
                    opt(t.rms_speed_error_m_s, "m/s"),
                    opt(t.rms_yaw_rate_error_rad_s, "rad/s"),
                    t.max_heading_error_rad
                );
                if let Some(rho) = t
                    .twin_imbalance
                    .filter(|r| r.abs() > twip_components::controller::TWIN_IMBALANCE_BOUND)
                {
                    let (more, less) = if rho > 0.0 {
                        ("right", "left")
                    } else {
                        ("left", "right")
                    };
                    println!(
                        "  WARNING   the wheels disagree going straight: the heading loop gave the {more} wheel {:.0} % of a wheel's mean torque more than the {less} ({:.1} s straight, Δτ/τ = {rho:+.3}): the two sides differ (motors of other constants, an encoder that miscounts, wheels of different sizes)",
                        200.0 * rho.abs(),
                        d.straight_s
                    );
                }
            }
        }
    }
}

/// Every set-point instance's figures summed, the fastest command the fastest.
pub(super) fn setpoint_figures<'a>(
    setpoints: impl Iterator<Item = &'a FinalReport>,
) -> Option<twip_components::setpoint::SetpointFigures> {
    setpoints
        .filter_map(|r| r.figures_as::<twip_components::setpoint::SetpointFigures>())
        .reduce(|a, b| twip_components::setpoint::SetpointFigures {
            commands: a.commands + b.commands,
            max_abs_forward_m_s: a.max_abs_forward_m_s.max(b.max_abs_forward_m_s),
            received_from_outside: a.received_from_outside + b.received_from_outside,
            link_losses: a.link_losses + b.link_losses,
        })
}

/// Every controller instance's driving figures as one: dead-man stops and stale cycles
/// summed, the first stop the earliest, the fastest reference the fastest (none when no
/// controller drove).
fn drive_figures<'a>(
    controllers: impl Iterator<Item = &'a FinalReport>,
) -> Option<twip_components::controller::DriveFigures> {
    controllers
        .filter_map(|r| {
            r.figures_as::<twip_components::controller::ControllerFigures>()
                .and_then(|f| f.drive)
        })
        .reduce(twip_components::controller::DriveFigures::merge)
}

/// Every controller's pick-up figures merged (none when no controller had the check).
pub(super) fn pick_up_figures<'a>(
    controllers: impl Iterator<Item = &'a FinalReport>,
) -> Option<twip_components::controller::PickUpFigures> {
    controllers
        .filter_map(|r| {
            r.figures_as::<twip_components::controller::ControllerFigures>()
                .and_then(|f| f.pick_up)
        })
        .reduce(twip_components::controller::PickUpFigures::merge)
}
