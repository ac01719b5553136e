use super::ControlLaw;
use crate::plan::{LeadLagConfig, PidConfig, TransferFunctionConfig};
use twip_model::ModelError;
use twip_model::poly::Poly;
use twip_model::tf::{DiscreteFilter, TransferFunction};

/// τ = C(s)·θ2 with C discretised by Tustin at the control rate. Anti-windup: while the
/// output is beyond the torque limit in the direction it is being pushed, the filter state is
/// frozen (conditional integration), so an integrating compensator cannot wind up during
/// saturation.
#[derive(Debug, Clone)]
pub struct TransferFunctionLaw {
    pub tf: TransferFunction,
    filter: DiscreteFilter,
    limit: f64,
}

impl TransferFunctionLaw {
    pub fn new(tf: TransferFunction, dt: f64, limit: f64) -> Result<Self, ModelError> {
        let d = tf.tustin(dt)?;
        Ok(TransferFunctionLaw {
            filter: DiscreteFilter::new(d),
            tf,
            limit,
        })
    }

    /// The thesis's lead-lag form gain·(1 + a·s)(1 + b·s)/(s·(1 + c·s)).
    pub fn lead_lag(cfg: &LeadLagConfig, dt: f64, limit: f64) -> Result<Self, ModelError> {
        Self::new(lead_lag_tf(cfg)?, dt, limit)
    }

    pub fn generic(cfg: &TransferFunctionConfig, dt: f64, limit: f64) -> Result<Self, ModelError> {
        if cfg.num.is_empty() || cfg.den.is_empty() {
            return Err(ModelError::Numerical(
                "a transfer function needs `num` and `den` (descending powers of s)".into(),
            ));
        }
        Self::new(TransferFunction::new(&cfg.num, &cfg.den)?, dt, limit)
    }

    /// PID with a filtered derivative: kp + ki/s + kd·s/(1 + s/ωf), as one Tustin filter.
    pub fn pid(cfg: &PidConfig, dt: f64, limit: f64) -> Result<Self, ModelError> {
        Self::new(pid_tf(cfg)?, dt, limit)
    }
}

pub fn lead_lag_tf(cfg: &LeadLagConfig) -> Result<TransferFunction, ModelError> {
    for (name, v) in [
        ("gain", cfg.gain),
        ("lead_zero_s", cfg.lead_zero_s),
        ("lag_zero_s", cfg.lag_zero_s),
        ("lead_pole_s", cfg.lead_pole_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(ModelError::Numerical(format!(
                "lead_lag.{name} must be a finite number > 0, got {v}"
            )));
        }
    }
    let num = Poly::desc(&[cfg.lead_zero_s, 1.0])
        .mul(&Poly::desc(&[cfg.lag_zero_s, 1.0]))
        .scale(cfg.gain);
    let den = Poly::desc(&[cfg.lead_pole_s, 1.0, 0.0]);
    let num_desc: Vec<f64> = num.0.iter().rev().copied().collect();
    let den_desc: Vec<f64> = den.0.iter().rev().copied().collect();
    TransferFunction::new(&num_desc, &den_desc)
}

pub fn pid_tf(cfg: &PidConfig) -> Result<TransferFunction, ModelError> {
    for (name, v) in [("kp", cfg.kp), ("ki", cfg.ki), ("kd", cfg.kd)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ModelError::Numerical(format!(
                "pid.{name} must be a finite number ≥ 0, got {v}"
            )));
        }
    }
    if !(cfg.derivative_cutoff_hz.is_finite() && cfg.derivative_cutoff_hz > 0.0) {
        return Err(ModelError::Numerical(format!(
            "pid.derivative_cutoff_hz must be > 0, got {}",
            cfg.derivative_cutoff_hz
        )));
    }
    let wf = 2.0 * core::f64::consts::PI * cfg.derivative_cutoff_hz;
    // Over the common denominator s·(1 + s/ωf).
    TransferFunction::new(
        &[cfg.kp / wf + cfg.kd, cfg.kp + cfg.ki / wf, cfg.ki],
        &[1.0 / wf, 1.0, 0.0],
    )
}

impl ControlLaw for TransferFunctionLaw {
    fn torque(&mut self, _t_s: f64, x: &[f64; 4]) -> f64 {
        let limit = self.limit;
        self.filter.step_with(x[2], |y| y.abs() <= limit)
    }

    fn reset(&mut self) {
        self.filter.reset();
    }

    fn describe(&self) -> String {
        format!("τ = C(s)·θ2, C(s) = {}", self.tf.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Worst deviation of the law's discrete step response from the continuous one, relative
    /// to the largest continuous value (Tustin acts like a step half a sample early).
    fn step_error(law: &mut TransferFunctionLaw, dt: f64, n: usize) -> f64 {
        let exact = law.tf.simulate(&vec![1.0; 2 * n + 2], dt / 2.0);
        let scale = exact.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        (0..n)
            .map(|k| {
                let y = law.filter.step(1.0);
                (y - exact[2 * k + 1]).abs() / scale
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn discretised_pid_and_lead_lag_match_their_continuous_step_responses() {
        let dt = 1e-3;
        // Tolerances, relative to the response's peak over the first 0.5 s at 1 kHz:
        // PID 4 %: its derivative filter pole (ωf = 2π·100 Hz, ωf·dt = 0.63) is where Tustin's
        // frequency warping shows, in the first milliseconds of the derivative kick;
        // lead-lag 0.5 %: its fastest pole is 50 rad/s.
        let mut pid = TransferFunctionLaw::pid(&PidConfig::default(), dt, f64::INFINITY).unwrap();
        let e = step_error(&mut pid, dt, 500);
        assert!(e < 0.04, "PID relative error {e}");
        // Past the kick (10 ms) the two agree to 0.5 %.
        let mut pid = TransferFunctionLaw::pid(&PidConfig::default(), dt, f64::INFINITY).unwrap();
        let exact = pid.tf.simulate(&vec![1.0; 1002], dt / 2.0);
        let scale = exact.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let late = (0..500)
            .map(|k| (pid.filter.step(1.0) - exact[2 * k + 1]).abs() / scale)
            .skip(10)
            .fold(0.0, f64::max);
        assert!(late < 5e-3, "PID relative error after the kick {late}");
        let mut ll =
            TransferFunctionLaw::lead_lag(&LeadLagConfig::default(), dt, f64::INFINITY).unwrap();
        let e = step_error(&mut ll, dt, 500);
        assert!(e < 5e-3, "lead-lag relative error {e}");
    }

    #[test]
    fn pid_defaults_are_the_thesis_compensator() {
        // 17 000 (s² + 16 s + 128)/s: zeros at −8 ± 8j (with a far derivative filter).
        let tf = pid_tf(&PidConfig {
            derivative_cutoff_hz: 1e7,
            ..Default::default()
        })
        .unwrap();
        let z = tf.zeros();
        assert!(
            z.iter()
                .any(|z| (z.re + 8.0).abs() < 1e-3 && (z.im - 8.0).abs() < 1e-3),
            "{z:?}"
        );
    }

    #[test]
    fn anti_windup_freezes_the_integrator_while_saturated() {
        let dt = 1e-3;
        let cfg = PidConfig {
            kp: 0.0,
            ki: 10.0,
            kd: 0.0,
            ..Default::default()
        };
        let mut free = TransferFunctionLaw::pid(&cfg, dt, f64::INFINITY).unwrap();
        let mut limited = TransferFunctionLaw::pid(&cfg, dt, 0.5).unwrap();
        let x = [0.0, 0.0, 1.0, 0.0];
        for _ in 0..1000 {
            free.torque(0.0, &x);
            limited.torque(0.0, &x);
        }
        // 1 s of error 1 rad with ki = 10: the free integrator is at 10 N·m, the limited one
        // stopped near the 0.5 N·m limit.
        assert!((free.torque(0.0, &x) - 10.0).abs() < 0.05);
        assert!(limited.torque(0.0, &x) < 0.6);
    }

    #[test]
    fn improper_and_empty_transfer_functions_are_refused() {
        let e = TransferFunctionLaw::generic(
            &TransferFunctionConfig {
                num: vec![1.0, 0.0, 0.0],
                den: vec![1.0, 0.0],
            },
            1e-3,
            2.5,
        )
        .unwrap_err();
        assert!(e.to_string().contains("not proper"));
        assert!(
            TransferFunctionLaw::generic(&TransferFunctionConfig::default(), 1e-3, 2.5).is_err()
        );
    }
}
