//! State estimation: raw readings → x = [θ1, θ1', θ2, θ2'] (and θ2'').
//!
//! Real, chosen by `estimator.kind`: [`FullStateKalmanFilter`] (with or without the gyro's
//! bias as a state), [`TiltBiasKalmanFilter`], [`ComplementaryFilter`], and the thesis's
//! signal path alone ([`MeasuredEstimator`]). Mock: [`TruthPassthrough`], a perfect
//! estimator that passes the simulator's true state through.
//!
//! Every one runs inside [`EstimatorStage`]: the stage checks the reading's channels
//! ([`SensorFaultDetector`]), leaves the faulty ones out of the estimate, applies the
//! per-state toggles (a state from the thesis's signal path instead of the estimator), and
//! flags the estimate faulty for good once a sensor has failed for more than
//! `faults.go_safe_after` readings in a row (an instance taking over stays safe: only a new
//! launch clears it). It never hands the controller a NaN.

pub mod butterworth;
pub mod compare;
mod complementary;
pub mod faults;
mod heading;
mod kalman;
pub mod measured;
mod mock;
pub mod node;
mod stage;
mod tilt_bias;

use crate::plan::{
    DesignModel, EstimatorConfig, EstimatorKind, Implementation, MeasuredToggles, Plan,
};
pub use complementary::ComplementaryFilter;
pub use faults::{FaultLimits, SensorFaultDetector};
pub use heading::HeadingTracker;
pub use kalman::{FullStateKalmanFilter, FullStateNoise};
pub use measured::{MeasuredEstimator, Measurement, ThesisSignalPath, WheelOdometry};
pub use mock::TruthPassthrough;
pub use stage::EstimatorStage;

/// The estimator as this crate runs it.
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Estimator,
    process: |ctx, rt| crate::runtime::finish(node::run(ctx), rt),
    in_process: Some(|plan| Ok(Box::new(EstimatorStage::from_plan(plan)))),
};
pub use tilt_bias::{TiltBiasKalmanFilter, TiltBiasNoise};
use twip_interfaces::{FLAG_FAULT, FLAG_SAFE_STOP, PlantState, SensorReading, StateEstimate};
use twip_model::params::{Params, SensorParams};

/// The estimator's own figures in its final report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorReport {
    /// Its sensor faults and consistency.
    pub estimator: EstimatorFigures,
}

/// What an estimator makes of one cycle. The stage starts each cycle from
/// [`Estimate::EMPTY`]: an estimator fills what it has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub x: [f64; 4],
    /// Covariance diagonal; NaN for a state without one.
    pub variance: [f64; 4],
    /// θ2'', rad/s²; NaN: take the signal path's.
    pub theta2_accel: f64,
    pub gyro_bias: f64,
    pub gyro_bias_variance: f64,
    pub innovation: [f64; 3],
    pub nis: f64,
    pub measurements_used: u32,
}

impl Estimate {
    pub const EMPTY: Estimate = Estimate {
        x: [f64::NAN; 4],
        variance: [f64::NAN; 4],
        theta2_accel: f64::NAN,
        gyro_bias: 0.0,
        gyro_bias_variance: f64::NAN,
        innovation: [f64::NAN; 3],
        nis: f64::NAN,
        measurements_used: 0,
    };
}

pub trait StateEstimator {
    /// Whether `estimate` needs the simulator's true state (only a desktop mock does).
    fn needs_truth(&self) -> bool {
        false
    }
    /// Estimates the state at the reading's cycle from `m` (its faulty channels NaN).
    /// `applied_torque` is the torque commanded for the previous cycle (the input of the
    /// prediction), `truth` the simulator's state of this cycle when available. Returns
    /// false when it could make no estimate (no usable reading yet, or a non-finite result).
    fn estimate(
        &mut self,
        m: &Measurement,
        applied_torque: f64,
        truth: Option<&PlantState>,
        out: &mut Estimate,
    ) -> bool;
    /// Continue from another estimator's estimate of the previous cycle (a swap): the next
    /// estimate starts from it instead of this estimator's own state.
    fn take_over(&mut self, _previous: &StateEstimate) {}
}

/// 1σ of the accelerometer's tilt from its noise alone, rad: near upright the x axis's noise
/// over its sensitivity (1 g ≙ 1 rad), the ADC's quantisation added.
pub fn derived_accel_tilt_std(s: &SensorParams) -> f64 {
    let q = s.adc_resolution_v;
    (s.accel_noise_v.powi(2) + q * q / 12.0).sqrt() / s.accel_sensitivity_v_g
}

/// 1σ of one gyro sample, rad/s.
pub fn derived_gyro_std(s: &SensorParams) -> f64 {
    let q = s.adc_resolution_v;
    (s.gyro_noise_v.powi(2) + q * q / 12.0).sqrt() / s.gyro_sensitivity_v_rad_s
}

/// 1σ of the encoder angle: one pulse's uniform quantisation, q/√12, rad.
pub fn derived_encoder_std(s: &SensorParams) -> f64 {
    core::f64::consts::TAU / s.encoder_pulses_per_rev as f64 / 12f64.sqrt()
}

/// The estimator `cfg` names, for a loop of period `dt` on the robot `params` describes.
pub fn build_estimator(
    cfg: &EstimatorConfig,
    params: &Params,
    dt: f64,
) -> Box<dyn StateEstimator + Send> {
    let s = &params.sensors;
    let g = &cfg.gyro_filter;
    let wheel = || WheelOdometry::new(g.order.max(1), g.wheel_speed_cutoff_hz, dt);
    let bias = (
        cfg.gyro_bias.walk_rad_s_sqrt_s,
        cfg.gyro_bias.initial_std_rad_s,
    );
    let full = |bias| {
        Box::new(FullStateKalmanFilter::new(
            params,
            dt,
            FullStateNoise {
                process_noise_torque_nm: cfg.process_noise_torque_nm,
                accel_tilt_std_rad: cfg
                    .accel_tilt_std_rad
                    .unwrap_or_else(|| derived_accel_tilt_std(s)),
                gyro_std_rad_s: derived_gyro_std(s),
                encoder_std_rad: derived_encoder_std(s),
                bias,
            },
            cfg.design_model == DesignModel::WithMotors,
        ))
    };
    match cfg.kind {
        EstimatorKind::FullStateKalman => full(None),
        EstimatorKind::FullStateBiasKalman => full(Some(bias)),
        EstimatorKind::TiltBiasKalman => Box::new(TiltBiasKalmanFilter::new(
            TiltBiasNoise {
                gyro_std_rad_s: derived_gyro_std(s),
                accel_tilt_std_rad: cfg.tilt_bias.accel_tilt_std_rad,
                trust_band_g: cfg.tilt_bias.trust_band_g,
                bias_walk_rad_s_sqrt_s: bias.0,
                bias_initial_std_rad_s: bias.1,
            },
            dt,
            wheel(),
        )),
        EstimatorKind::Complementary => Box::new(ComplementaryFilter::new(
            cfg.complementary.cutoff_hz,
            dt,
            wheel(),
        )),
        EstimatorKind::Measured => Box::new(MeasuredEstimator::new(signal_path(cfg, dt))),
    }
}

fn signal_path(cfg: &EstimatorConfig, dt: f64) -> ThesisSignalPath {
    let g = &cfg.gyro_filter;
    ThesisSignalPath::new(g.order, g.cutoff_hz, g.wheel_speed_cutoff_hz, dt)
}

/// What an estimator did over a run, for its final report and the summary.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorFigures {
    /// `estimator.kind`, or `truth` for the mock.
    pub kind: String,
    /// Faulty readings per channel (`accel_x`, …), channels with none left out.
    pub faulty_readings: Vec<(String, u64)>,
    /// The cycle from which every estimate was flagged faulty (a sensor failed for
    /// `go_safe_after` readings in a row), and the channels faulty then.
    pub went_safe_at_cycle: Option<u64>,
    pub went_safe_channels: Vec<String>,
    /// Mean NIS per measurement used (≈ 1 for a consistent filter), and the share of cycles
    /// whose NIS lies below the χ² 95 % quantile of its degrees of freedom (≈ 0.95); until
    /// it went safe.
    pub nis_per_measurement: Option<f64>,
    pub nis_within_95: Option<f64>,
}

/// The channel names, in `SENSOR_*` bit order.
pub const CHANNEL_NAMES: [&str; 5] = [
    "accel_x",
    "accel_y",
    "gyro",
    "encoder_left",
    "encoder_right",
];

/// Every `SENSOR_*` bit.
pub const ALL_CHANNELS: u32 = (1 << CHANNEL_NAMES.len()) - 1;

/// χ² 95 % quantiles for 1, 2 and 3 degrees of freedom.
pub const CHI2_95: [f64; 3] = [3.841, 5.991, 7.815];

fn channel_names(bits: u32) -> Vec<String> {
    (0..CHANNEL_NAMES.len())
        .filter(|i| bits & (1 << i) != 0)
        .map(|i| CHANNEL_NAMES[i].to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::LaunchFile;

    fn stage(extra: &str) -> EstimatorStage {
        let text = format!("[run]\nclock = \"lockstep\"\n{extra}");
        EstimatorStage::from_plan(&Plan {
            launch_file: "x.toml".into(),
            base_dir: std::env::temp_dir(),
            prefix: "t".into(),
            launch: LaunchFile::parse(&text, "x.toml").unwrap(),
            params: Params::thesis(),
            effects: Default::default(),
            run_dir: None,
        })
    }

    fn upright(k: u64) -> SensorReading {
        let mut r = SensorReading {
            // Noise-like wiggle, so nothing looks frozen.
            accel_x_v: 2.5 + 1e-4 * (k % 5) as f64,
            accel_y_v: 3.5,
            gyro_v: 2.5 - 1e-4 * (k % 3) as f64,
            ..Default::default()
        };
        r.header.cycle = k;
        r
    }

    /// A faulty channel is left out and the estimate stays usable, until `go_safe_after`
    /// readings in a row: then every estimate is faulty for good, its state finite.
    #[test]
    fn it_goes_safe_after_its_count_of_faulty_readings_and_stays_safe() {
        let mut s = stage("[estimator.faults]\ngo_safe_after = 3\n");
        let mut out = StateEstimate::default();
        for k in 0..10 {
            s.estimate(&upright(k), 0.0, None, &mut out);
            assert_eq!(out.header.flags & FLAG_FAULT, 0, "cycle {k}");
        }
        let mut flags = vec![];
        for k in 10..20 {
            let mut r = upright(k);
            r.gyro_v = f64::NAN;
            let mut out = StateEstimate::default();
            s.estimate(&r, 0.0, None, &mut out);
            assert!(out.x.iter().all(|v| v.is_finite()), "{out:?}");
            assert_eq!(out.faulty_sensors, twip_interfaces::SENSOR_GYRO);
            flags.push(out.header.flags & FLAG_FAULT != 0);
        }
        // Readings 1–3 predicted without the gyro; from the 4th the estimate is faulty.
        assert_eq!(flags[..3], [false; 3], "{flags:?}");
        assert!(flags[3..].iter().all(|f| *f), "{flags:?}");
        let mut out = StateEstimate::default();
        s.estimate(&upright(20), 0.0, None, &mut out);
        assert_ne!(out.header.flags & FLAG_FAULT, 0, "safe for good");
        let f = s.figures();
        assert_eq!(f.went_safe_at_cycle, Some(13));
        assert_eq!(f.went_safe_channels, ["gyro"]);
        assert_eq!(f.faulty_readings, [("gyro".to_string(), 10)]);
    }

    /// An instance taking over from one that went safe stays safe.
    #[test]
    fn going_safe_survives_a_swap() {
        let mut s = stage("[estimator.faults]\ngo_safe_after = 0\n");
        let mut out = StateEstimate::default();
        s.estimate(&upright(0), 0.0, None, &mut out);
        let mut r = upright(1);
        r.gyro_v = f64::NAN;
        let mut out = StateEstimate::default();
        s.estimate(&r, 0.0, None, &mut out);
        assert_ne!(out.header.flags & FLAG_SAFE_STOP, 0);
        out.header.cycle = 1;
        let mut next = stage("[estimator]\nkind = \"complementary\"\n");
        next.take_over(2, &out);
        let mut after = StateEstimate::default();
        next.estimate(&upright(2), 0.0, None, &mut after);
        assert_ne!(after.header.flags & FLAG_FAULT, 0, "still safe");
        assert_eq!(next.figures().went_safe_at_cycle, Some(2));
    }

    /// A sample the driver flagged (the real sensor holds the last good values) is believed
    /// in none of its channels.
    #[test]
    fn a_reading_the_driver_flagged_is_not_believed() {
        let mut s = stage("");
        let mut out = StateEstimate::default();
        s.estimate(&upright(0), 0.0, None, &mut out);
        let mut r = upright(1);
        r.header.flags = FLAG_FAULT;
        let mut out = StateEstimate::default();
        s.estimate(&r, 0.0, None, &mut out);
        assert_eq!(out.faulty_sensors, ALL_CHANNELS);
        assert_eq!(out.measurements_used, 0);
        assert_eq!(
            out.header.flags & FLAG_FAULT,
            0,
            "one reading is not yet a failure"
        );
    }

    /// A toggled state comes from the signal path; with its sensor faulty, from the filter.
    #[test]
    fn a_toggle_takes_the_measurement_unless_its_sensor_is_faulty() {
        let mut s = stage("[estimator.measured]\ntheta2 = true\n");
        let mut out = StateEstimate::default();
        for k in 0..5 {
            s.estimate(&upright(k), 0.0, None, &mut out);
        }
        assert_eq!(out.x[2], out.measured_tilt_rad);
        let mut r = upright(5);
        r.accel_x_v = f64::NAN;
        s.estimate(&r, 0.0, None, &mut out);
        assert!(
            out.x[2].is_finite() && out.measured_tilt_rad.is_nan(),
            "{out:?}"
        );
    }
}
