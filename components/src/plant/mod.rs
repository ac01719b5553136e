//! The plant simulator (desktop only): integrates the nonlinear model with the DC motors
//! under voltage drive, applies the launch file's pushes, and is the clock of the loop.

pub mod devices;
pub mod node;
mod stage;

/// The plant simulator as this crate runs it.
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Plant,
    process: |ctx, rt| crate::runtime::finish(node::run(ctx), rt),
    in_process: Some(|plan| Ok(Box::new(PlantSimulator::for_plan(plan)?))),
};

use crate::plan::{Disturbance, PlantConfig};
use serde::{Deserialize, Serialize};
use twip_interfaces::PlantState;
use twip_model::dynamics::{Inputs, PlantModel, State};
use twip_model::effects::{ActuatorChain, Effects, TruePlant};
use twip_model::params::Params;
use twip_model::turning::{Inputs3, State3, TurningModel};

/// The plant simulator's own figures in its final report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantFigures {
    pub plant: PlantReport,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    pub steps: u64,
    pub sim_time_s: f64,
    pub max_abs_tilt_rad: f64,
    pub rms_tilt_rad: f64,
    pub max_abs_motor_torque_nm: f64,
    /// Steps whose motor command was not the one of that cycle (realtime: late; lockstep:
    /// never).
    pub late_commands: u64,
    /// Realtime steps that started more than a period late.
    pub overruns: u64,
    /// The first cycles whose command was late (at most [`MAX_LATE_CYCLES`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub late_cycles: Vec<u64>,
    /// The slowest recovery: time after the end of a push until |θ2| stayed inside the settle
    /// band, s; none if a push never settled (or there was no push).
    pub settle_time_s: Option<f64>,
    /// Largest |θ2| after any push began, rad.
    pub max_abs_tilt_after_push_rad: Option<f64>,
    /// Every push that has ended, in time order.
    pub pushes: Vec<PushRecovery>,
    /// When |θ2| first went past the controller's fall cut-off (the robot fell), s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fell_at_s: Option<f64>,
    /// FNV-1a over the bits of every state: equal digests, identical trajectories.
    pub trajectory_digest: String,
    /// Where the robot is at the end: the wheels' rolling distance from the start, m.
    #[serde(default)]
    pub final_position_m: f64,
    /// A plant that turns: where it went over the ground.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turning: Option<TurningReport>,
}

/// Where a turning plant went: top view, x along the starting heading, y to its left.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TurningReport {
    pub start_position_m: [f64; 2],
    pub final_position_m: [f64; 2],
    pub final_heading_rad: f64,
    /// The axle's midpoint every [`PATH_EVERY_S`] (at most [`MAX_PATH_POINTS`]), m.
    pub path_m: Vec<[f64; 2]>,
}

impl TurningReport {
    /// How far from its start the robot ended, m.
    pub fn distance_from_start_m(&self) -> f64 {
        let [a, b] = self.start_position_m;
        let [x, y] = self.final_position_m;
        (x - a).hypot(y - b)
    }
}

/// The path's sampling, s, and its length: 0.05 s, so 10 minutes of driving.
pub const PATH_EVERY_S: f64 = 0.05;
pub const MAX_PATH_POINTS: usize = 12_000;

/// How many late cycles a plant report lists.
pub const MAX_LATE_CYCLES: usize = 4096;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PushRecovery {
    pub at_s: f64,
    /// Largest |θ2| from the push's start until the next push, rad.
    pub max_abs_tilt_rad: f64,
    /// Time after the push ended until |θ2| stayed inside the settle band, s.
    pub settle_time_s: Option<f64>,
}

/// Pure simulation: one call per control period, no clock, no I/O.
#[derive(Debug, Clone)]
pub struct PlantSimulator {
    model: PlantModel,
    x: State,
    step: u64,
    dt: f64,
    substeps: u32,
    disturbances: Vec<Disturbance>,
    settle_band: f64,
    last_inputs: Inputs,
    stats: Stats,
    /// The robot's unmodelled effects, when a truth simulation asks for them.
    truth: Option<Truth>,
    /// r, m: the wheel angle as a distance.
    wheel_radius_m: f64,
    /// The heading and the path over the ground, when the robot turns (a launch that drives).
    turning: Option<Turning>,
    /// `[plant] motor_scale`, for the turning model.
    motor_scale: [f64; 2],
    /// `[plant] crossed_motors`, for the turning model.
    crossed_motors: bool,
    /// `[[plant.pick_up]]`: the windows a hand holds the robot (start, end, s), and the robot
    /// then (the body held, the wheels in the air: [`wheels_up`]'s model).
    pick_ups: Vec<(f64, f64)>,
    held: PlantModel,
}

/// What a plant that turns adds: its model, the heading and the path over the ground.
#[derive(Debug, Clone)]
struct Turning {
    model: TurningModel,
    /// [ψ, ψ'].
    yaw: [f64; 2],
    /// The axle's midpoint over the ground, m.
    position: [f64; 2],
    start: [f64; 2],
    /// Sampled every `path_every` steps, its capacity reserved (no allocation in a cycle).
    path: Vec<[f64; 2]>,
    path_every: u64,
}

/// The plant with effects: its own model, actuator chain and rotor state (backlash).
#[derive(Debug, Clone)]
struct Truth {
    plant: TruePlant,
    chain: ActuatorChain,
    rotor: [f64; 2],
}

#[derive(Debug, Clone, Default)]
struct Stats {
    max_abs_tilt: f64,
    sum_sq_tilt: f64,
    max_abs_torque: f64,
    samples: u64,
    digest: u64,
    /// One entry per push, in time order.
    pushes: Vec<PushTrack>,
    /// |θ2| beyond this is a fallen robot (the controller's fall cut-off), rad.
    fall_tilt: f64,
    /// When |θ2| first went beyond `fall_tilt`, s.
    fell_at: Option<f64>,
}

/// Recovery from one push: tracked from its start until the next push starts.
#[derive(Debug, Clone, Default)]
struct PushTrack {
    start: f64,
    end: f64,
    /// Start of the next push (or infinity).
    until: f64,
    max_abs_tilt: f64,
    /// Last time |θ2| was outside the settle band after this push ended.
    last_outside: Option<f64>,
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// The robot on a stand, wheels in the air, as the same equations: no wheel rolls the robot
/// (radius → 0: the wheels' inertia is their own, I1, and no reaction couples them to the
/// body) and the body is held (its inertia → ∞ and no weight on it: it stays at its initial
/// tilt). The motors, their back-EMF, the bearing and every effect of an effects file act
/// as on the ground.
fn wheels_up(p: &Params) -> Params {
    let mut a = p.clone();
    a.body.wheel_radius_m = 0.0;
    a.body.com_distance_m = 0.0;
    a.body.body_inertia_kgm2 = 1e12;
    a
}

impl PlantSimulator {
    pub fn new(params: &Params, cfg: &PlantConfig, dt: f64) -> Self {
        Self::with_effects(params, cfg, dt, &Effects::default())
    }

    /// A simulator of the robot with unmodelled effects (none: the nominal robot).
    pub fn with_effects(params: &Params, cfg: &PlantConfig, dt: f64, effects: &Effects) -> Self {
        // The robot as it is, where it differs from its parameter file.
        let mut actual = effects.actual_params(params);
        if cfg.wheels_up {
            actual = wheels_up(&actual);
        }
        let params = &actual;
        let build = |params: &Params| {
            let mut m = PlantModel::with_motors(params);
            if !cfg.back_emf {
                // Voltage drive without back-EMF: zero Ke.
                if let Some(d) = m.motor.as_mut() {
                    d.ke = 0.0;
                }
            }
            m
        };
        let model = build(params);
        let held = build(&wheels_up(params));
        let mut windows: Vec<(f64, f64)> = cfg
            .disturbance
            .iter()
            .map(|d| (d.at_s, d.at_s + d.duration_s))
            .collect();
        windows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let pushes = (0..windows.len())
            .map(|i| PushTrack {
                start: windows[i].0,
                end: windows[i].1,
                until: windows.get(i + 1).map(|w| w.0).unwrap_or(f64::INFINITY),
                ..Default::default()
            })
            .collect();
        let mut sim = PlantSimulator {
            model,
            x: State::from(cfg.initial_state),
            step: 0,
            dt,
            substeps: cfg.substeps.max(1),
            disturbances: cfg.disturbance.clone(),
            settle_band: cfg.settle_band_rad,
            last_inputs: Inputs::default(),
            stats: Stats {
                digest: FNV_OFFSET,
                pushes,
                fall_tilt: f64::INFINITY,
                ..Default::default()
            },
            truth: None,
            wheel_radius_m: params.body.wheel_radius_m,
            turning: None,
            motor_scale: cfg.motor_scale,
            crossed_motors: cfg.crossed_motors,
            pick_ups: cfg
                .pick_up
                .iter()
                .map(|u| (u.at_s, u.at_s + u.duration_s))
                .collect(),
            held,
        };
        if !effects.is_empty() {
            let plant = TruePlant::new(sim.model.clone(), effects);
            sim.substeps = sim.substeps.max(plant.substeps_needed(dt));
            sim.truth = Some(Truth {
                plant,
                chain: ActuatorChain::new(effects, dt),
                rotor: [
                    cfg.initial_state[0] - cfg.initial_state[2],
                    cfg.initial_state[1] - cfg.initial_state[3],
                ],
            });
        }
        sim.observe();
        sim
    }

    /// The plant of a plan: the robot with the plan's effects, marked fallen past the
    /// controller's cut-off, and turning when the plan drives (a set-point). A turning plant
    /// with effects is refused: the effects' model (friction, backlash per rotor) is planar.
    pub fn for_plan(plan: &crate::plan::Plan) -> crate::Result<Self> {
        let sim = PlantSimulator::with_effects(
            &plan.params,
            &plan.launch.plant,
            plan.period_s(),
            &plan.effects,
        )
        .with_fall_tilt(plan.launch.controller.fall_cutoff_rad);
        if !plan.effects.is_empty() && !plan.launch.plant.pick_up.is_empty() {
            return Err(crate::Error::Config(format!(
                "{}: [[plant.pick_up]] holds the nominal robot; the effects' model (friction and \
                 backlash per rotor) has no hand to hold it: simulate effects without pick-ups",
                plan.launch_file
            )));
        }
        if !plan.has_role(twip_interfaces::Role::Setpoint) {
            return Ok(sim);
        }
        if !plan.effects.is_empty() {
            return Err(crate::Error::Config(format!(
                "{}: [setpoint] drives a robot that turns, and the effects' model is planar \
                 (friction and backlash per rotor of one wheel axis): simulate effects without \
                 [setpoint]",
                plan.launch_file
            )));
        }
        sim.turning(&plan.params)
            .map_err(|e| crate::Error::Config(format!("{}: {e}", plan.launch_file)))
    }

    /// The same robot able to turn: its heading and its path over the ground are simulated
    /// (the parameter file's `[turning]` geometry, or the thesis's as assumed), starting at
    /// heading 0 at the origin. With equal voltages its planar state is the planar plant's
    /// to the bit.
    pub fn turning(mut self, params: &Params) -> Result<Self, String> {
        if self.truth.is_some() {
            return Err("a plant with effects does not turn (their model is planar)".into());
        }
        let mut model = TurningModel::new(params, &params.turning_geometry(), self.model.clone())?;
        model.motor_scale = self.motor_scale;
        let start = [self.x[0] * self.wheel_radius_m, 0.0];
        self.turning = Some(Turning {
            model,
            yaw: [0.0; 2],
            position: start,
            start,
            path: Vec::with_capacity(MAX_PATH_POINTS),
            path_every: ((PATH_EVERY_S / self.dt).round() as u64).max(1),
        });
        // The path's first point.
        if let Some(t) = self.turning.as_mut() {
            t.path.push(t.position);
        }
        Ok(self)
    }

    /// Marks the robot fallen once |θ2| goes beyond `rad` (the controller's fall cut-off;
    /// by default never): the report's `fell_at_s`.
    pub fn with_fall_tilt(mut self, rad: f64) -> Self {
        self.stats.fall_tilt = rad;
        if self.x[2].abs() > rad {
            self.stats.fell_at.get_or_insert(self.time_s());
        }
        self
    }

    pub fn step_index(&self) -> u64 {
        self.step
    }

    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.dt
    }

    pub fn state(&self) -> &State {
        &self.x
    }

    /// External torque on the body at time t, N·m (sum of active pushes).
    pub fn disturbance_at(&self, t: f64) -> f64 {
        self.disturbances
            .iter()
            .filter(|d| t >= d.at_s && t < d.at_s + d.duration_s)
            .map(|d| d.torque_nm)
            .sum()
    }

    /// Advances one control period with the motor voltages held (non-finite voltages are
    /// treated as 0 V: an H-bridge cannot output NaN).
    pub fn step(&mut self, voltage_v: [f64; 2]) {
        let mut v = voltage_v.map(|v| if v.is_finite() { v } else { 0.0 });
        let h = self.dt / self.substeps as f64;
        let t0 = self.time_s();
        if let Some(t) = self.truth.as_mut() {
            v = t.chain.apply(v, self.dt);
        }
        for i in 0..self.substeps {
            let u = Inputs {
                voltage_v: v,
                wheel_torque_nm: 0.0,
                disturbance_nm: self.disturbance_at(t0 + i as f64 * h),
            };
            let held = self.held_at(t0 + i as f64 * h);
            match (self.truth.as_mut(), self.turning.as_mut()) {
                // Held by a hand: the body at rest where it is, the wheels turning in the
                // air (both alike: their difference is not simulated), the robot's heading
                // and place over the ground kept.
                (None, turning) if held => {
                    self.x[3] = 0.0;
                    self.x = self.held.rk4_step(&self.x, &u, h);
                    if let Some(tu) = turning {
                        tu.yaw[1] = 0.0;
                    }
                }
                (None, Some(tu)) => {
                    let x = self.x;
                    let x6 = State3::new(x[0], x[1], x[2], x[3], tu.yaw[0], tu.yaw[1]);
                    // Crossed leads: each driver's voltage reaches the other side's motor.
                    let v = if self.crossed_motors {
                        [u.voltage_v[1], u.voltage_v[0]]
                    } else {
                        u.voltage_v
                    };
                    let u3 = Inputs3 {
                        voltage_v: v,
                        wheel_torque_nm: [0.0; 2],
                        disturbance_nm: u.disturbance_nm,
                    };
                    let n = tu.model.rk4_step(&x6, &u3, h);
                    // The rolling along the mean heading of the substep (second order, as
                    // the heading changes little in one).
                    let (s, c) = (0.5 * (x6[4] + n[4])).sin_cos();
                    let ds = (n[0] - x6[0]) * self.wheel_radius_m;
                    tu.position[0] += ds * c;
                    tu.position[1] += ds * s;
                    self.x = State::new(n[0], n[1], n[2], n[3]);
                    tu.yaw = [n[4], n[5]];
                }
                (None, None) => self.x = self.model.rk4_step(&self.x, &u, h),
                (Some(t), _) => {
                    let x = self.x;
                    let x6 = [x[0], x[1], x[2], x[3], t.rotor[0], t.rotor[1]];
                    let n = t.plant.rk4_step(&x6, &u, h);
                    self.x = State::new(n[0], n[1], n[2], n[3]);
                    t.rotor = [n[4], n[5]];
                }
            }
            self.last_inputs = u;
        }
        if let Some(t) = self.truth.as_mut() {
            t.plant.advance(self.dt);
        }
        self.step += 1;
        self.observe();
    }

    /// Whether a hand holds the robot at time t, s.
    fn held_at(&self, t: f64) -> bool {
        self.pick_ups.iter().any(|&(a, b)| t >= a && t < b)
    }

    /// (θ1'', θ2'') and the torque on the wheels in the current state.
    fn accelerations_and_torque(&self) -> (f64, f64, f64) {
        if self.truth.is_none() && self.held_at(self.time_s()) {
            let (q1, _) = self.held.accelerations(&self.x, &self.last_inputs);
            return (q1, 0.0, self.held.wheel_torque(&self.x, &self.last_inputs));
        }
        if let (None, Some(tu)) = (&self.truth, &self.turning) {
            let x = self.x;
            let x6 = State3::new(x[0], x[1], x[2], x[3], tu.yaw[0], tu.yaw[1]);
            let u3 = Inputs3 {
                voltage_v: self.last_inputs.voltage_v,
                wheel_torque_nm: [0.0; 2],
                disturbance_nm: self.last_inputs.disturbance_nm,
            };
            let (q1, q2, _) = tu.model.accelerations(&x6, &u3);
            let [l, r] = tu.model.wheel_torques(&x6, &u3);
            return (q1, q2, l + r);
        }
        match &self.truth {
            None => {
                let (q1, q2) = self.model.accelerations(&self.x, &self.last_inputs);
                (q1, q2, self.model.wheel_torque(&self.x, &self.last_inputs))
            }
            Some(t) => {
                let x = self.x;
                let x6 = [x[0], x[1], x[2], x[3], t.rotor[0], t.rotor[1]];
                let d = t.plant.derivatives(&x6, &self.last_inputs);
                (d[1], d[3], t.plant.wheel_torque(&x6, &self.last_inputs))
            }
        }
    }

    fn observe(&mut self) {
        let band = self.settle_band;
        let (_, _, tau) = self.accelerations_and_torque();
        let s = &mut self.stats;
        let tilt = self.x[2];
        s.max_abs_tilt = s.max_abs_tilt.max(tilt.abs());
        if tilt.abs() > s.fall_tilt && s.fell_at.is_none() {
            s.fell_at = Some(self.step as f64 * self.dt);
        }
        s.sum_sq_tilt += tilt * tilt;
        s.samples += 1;
        s.max_abs_torque = s.max_abs_torque.max(tau.abs());
        if let Some(t) = self.turning.as_mut()
            && self.step.is_multiple_of(t.path_every)
            && self.step > 0
            && t.path.len() < t.path.capacity()
        {
            t.path.push(t.position);
        }
        // Over the planar state only, turning or not: a turn changes it (the heading's rate
        // enters the forward and tilt equations), and a drive without one keeps the digest
        // it had on the planar plant.
        for v in self.x.iter() {
            for b in v.to_bits().to_le_bytes() {
                s.digest = (s.digest ^ b as u64).wrapping_mul(FNV_PRIME);
            }
        }
        let t = self.step as f64 * self.dt;
        for p in s.pushes.iter_mut().filter(|p| t >= p.start && t < p.until) {
            p.max_abs_tilt = p.max_abs_tilt.max(tilt.abs());
            if t >= p.end && tilt.abs() >= band {
                p.last_outside = Some(t);
            }
        }
    }

    /// Fills the wire sample of the current state (header left to the harness).
    /// Forward speed over the ground, m/s (the wheels' rolling speed).
    pub fn ground_speed_m_s(&self) -> f64 {
        self.x[1] * self.wheel_radius_m
    }

    pub fn fill(&self, out: &mut PlantState) {
        let (q1, q2, tau) = self.accelerations_and_torque();
        out.sim_time_ns = (self.time_s() * 1e9).round() as u64;
        out.theta1_rad = self.x[0];
        out.theta1_rate_rad_s = self.x[1];
        out.theta2_rad = self.x[2];
        out.theta2_rate_rad_s = self.x[3];
        out.theta1_accel_rad_s2 = q1;
        out.theta2_accel_rad_s2 = q2;
        out.applied_voltage_v = self.last_inputs.voltage_v;
        out.motor_torque_nm = tau;
        out.disturbance_torque_nm = self.last_inputs.disturbance_nm;
        let (yaw, position) = self.heading_and_position();
        out.yaw_rad = yaw[0];
        out.yaw_rate_rad_s = yaw[1];
        out.position_m = position;
    }

    /// [ψ, ψ'] and where the axle's midpoint is over the ground, m (a planar plant: heading 0,
    /// straight along x).
    pub fn heading_and_position(&self) -> ([f64; 2], [f64; 2]) {
        match &self.turning {
            Some(t) => (t.yaw, t.position),
            None => ([0.0; 2], [self.x[0] * self.wheel_radius_m, 0.0]),
        }
    }

    pub fn report(&self) -> PlantReport {
        let s = &self.stats;
        let t_end = self.time_s();
        let pushes: Vec<PushRecovery> = s
            .pushes
            .iter()
            .filter(|p| t_end >= p.end)
            .map(|p| {
                // Settled if it was inside the band for the rest of the push's window.
                let window_end = p.until.min(t_end);
                let settle_time_s = match p.last_outside {
                    Some(t) if t + self.dt >= window_end => None,
                    Some(t) => Some(t + self.dt - p.end),
                    None => Some(0.0),
                };
                PushRecovery {
                    at_s: p.start,
                    max_abs_tilt_rad: p.max_abs_tilt,
                    settle_time_s,
                }
            })
            .collect();
        // The slowest recovery; none if any push did not settle.
        let settle_time_s = if pushes.is_empty() {
            None
        } else {
            pushes
                .iter()
                .map(|p| p.settle_time_s)
                .try_fold(0.0f64, |acc, s| s.map(|s| acc.max(s)))
        };
        PlantReport {
            steps: self.step,
            sim_time_s: t_end,
            max_abs_tilt_rad: s.max_abs_tilt,
            rms_tilt_rad: (s.sum_sq_tilt / s.samples.max(1) as f64).sqrt(),
            max_abs_motor_torque_nm: s.max_abs_torque,
            late_commands: 0,
            late_cycles: vec![],
            overruns: 0,
            settle_time_s,
            max_abs_tilt_after_push_rad: pushes.iter().map(|p| p.max_abs_tilt_rad).reduce(f64::max),
            pushes,
            fell_at_s: s.fell_at,
            trajectory_digest: format!("{:016x}", s.digest),
            final_position_m: self.x[0] * self.wheel_radius_m,
            turning: self.turning.as_ref().map(|t| TurningReport {
                start_position_m: t.start,
                final_position_m: t.position,
                final_heading_rad: t.yaw[0],
                path_m: t.path.clone(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg_with_push() -> PlantConfig {
        PlantConfig {
            initial_state: [0.0; 4],
            disturbance: vec![Disturbance {
                at_s: 0.1,
                duration_s: 0.05,
                torque_nm: 1.0,
            }],
            ..Default::default()
        }
    }

    #[test]
    fn push_tilts_the_body_forward_and_digest_tracks_the_trajectory() {
        let p = Params::thesis();
        let mut a = PlantSimulator::new(&p, &cfg_with_push(), 1e-3);
        let mut b = PlantSimulator::new(&p, &cfg_with_push(), 1e-3);
        for _ in 0..200 {
            a.step([0.0, 0.0]);
            b.step([0.0, 0.0]);
        }
        assert!(a.state()[2] > 0.001, "pushed forward: {}", a.state()[2]);
        assert_eq!(a.report().trajectory_digest, b.report().trajectory_digest);
        b.step([0.1, 0.1]);
        a.step([0.0, 0.0]);
        assert_ne!(a.report().trajectory_digest, b.report().trajectory_digest);
        // Unactuated it falls: never settles.
        for _ in 0..800 {
            a.step([0.0, 0.0]);
        }
        assert!(a.state()[2] > 0.05);
        assert_eq!(a.report().settle_time_s, None);
    }

    #[test]
    fn on_a_stand_the_body_is_held_and_the_wheels_spin_on_their_own_inertia() {
        // The thesis's robot, both motors at 2 V from rest, no back-EMF: the wheels'
        // acceleration is count·Kt/R·V / I1 (0.32 kg·m²), with the bearing's drag only, and the
        // body does not move; on the ground the same voltage would roll the robot and tilt it.
        let p = Params::thesis();
        let cfg = PlantConfig {
            initial_state: [0.0; 4],
            wheels_up: true,
            back_emf: false,
            ..Default::default()
        };
        let mut a = PlantSimulator::new(&p, &cfg, 1e-3);
        for _ in 0..100 {
            a.step([2.0, 2.0]);
        }
        let want = 2.0 * 1.483 / 4.7 * 2.0 / 0.32;
        let rate = a.state()[1] / 0.1;
        assert!((rate / want - 1.0).abs() < 1e-3, "{rate} vs {want}");
        assert!(
            a.state()[2].abs() < 1e-9 && a.state()[3].abs() < 1e-9,
            "{:?}",
            a.state()
        );
        let mut ground = PlantSimulator::new(
            &p,
            &PlantConfig {
                wheels_up: false,
                ..cfg
            },
            1e-3,
        );
        for _ in 0..100 {
            ground.step([2.0, 2.0]);
        }
        assert!(ground.state()[2].abs() > 1e-3, "{:?}", ground.state());
    }

    #[test]
    fn nan_voltage_is_applied_as_zero() {
        let p = Params::thesis();
        let mut a = PlantSimulator::new(&p, &PlantConfig::default(), 1e-3);
        a.step([f64::NAN, f64::INFINITY]);
        assert!(a.state().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn upright_robot_with_no_push_reports_no_settle_time() {
        let p = Params::thesis();
        let cfg = PlantConfig {
            initial_state: [0.0; 4],
            ..Default::default()
        };
        let mut a = PlantSimulator::new(&p, &cfg, 1e-3);
        a.step([0.0, 0.0]);
        let r = a.report();
        assert_eq!(
            (r.steps, r.settle_time_s, r.max_abs_tilt_rad),
            (1, None, 0.0)
        );
    }
}
