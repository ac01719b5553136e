//! The thesis's gyro filter: "a low-pass Butterworth filter was used to filter the signal"
//! (§7). The thesis gives neither order nor cutoff; both are the launch file's.
//!
//! Design: the analog Butterworth prototype of order n split into second-order sections (and
//! one first-order section for an odd order), each mapped to discrete time by the bilinear
//! transform with the cutoff prewarped, so the digital filter is −3 dB exactly at the cutoff.
//! Fixed-size state: no allocation per sample.

use core::f64::consts::PI;

/// Highest order supported (four second-order sections).
pub const MAX_ORDER: u32 = 8;

/// One section in transposed direct form II; a first-order section has b2 = a2 = 0.
#[derive(Debug, Clone, Copy, Default)]
struct Section {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl Section {
    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// The state of a section that has seen `x` for ever (its DC gain is 1).
    fn settle(&mut self, x: f64) {
        self.z[0] = x * (1.0 - self.b[0]);
        self.z[1] = x * (self.b[2] - self.a[1]);
    }
}

/// A digital Butterworth low-pass; order 0 passes the signal through.
#[derive(Debug, Clone)]
pub struct ButterworthLowPass {
    sections: [Section; 4],
    count: usize,
    started: bool,
    last: f64,
}

impl ButterworthLowPass {
    /// Order `order` (0..=8) with its −3 dB point at `cutoff_hz`, sampled every `dt` s.
    /// A cutoff at or above half the sampling rate passes the signal through (order 0).
    pub fn new(order: u32, cutoff_hz: f64, dt: f64) -> Self {
        let below_nyquist = cutoff_hz > 0.0 && cutoff_hz * dt < 0.5;
        let order = if below_nyquist {
            order.min(MAX_ORDER)
        } else {
            0
        };
        let k = (PI * cutoff_hz * dt).tan();
        let mut sections = [Section::default(); 4];
        let mut count = 0;
        for i in 1..=order / 2 {
            // The i-th conjugate pole pair of the prototype: Q = 1 / (2 sin((2i − 1)π / 2n)).
            let q = 1.0 / (2.0 * ((2 * i - 1) as f64 * PI / (2 * order) as f64).sin());
            let norm = 1.0 / (1.0 + k / q + k * k);
            let b0 = k * k * norm;
            sections[count] = Section {
                b: [b0, 2.0 * b0, b0],
                a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
                z: [0.0; 2],
            };
            count += 1;
        }
        if order % 2 == 1 {
            let norm = 1.0 / (1.0 + k);
            sections[count] = Section {
                b: [k * norm, k * norm, 0.0],
                a: [(k - 1.0) * norm, 0.0],
                z: [0.0; 2],
            };
            count += 1;
        }
        ButterworthLowPass {
            sections,
            count,
            started: false,
            last: f64::NAN,
        }
    }

    /// Filters one sample. The first sample settles the filter on it (no start-up transient
    /// from zero). A non-finite sample is not taken in: the output is the last one again (NaN before
    /// the first sample).
    pub fn step(&mut self, x: f64) -> f64 {
        if !x.is_finite() {
            return self.last;
        }
        if !self.started {
            for s in &mut self.sections[..self.count] {
                s.settle(x);
            }
            self.started = true;
        }
        let mut y = x;
        for s in &mut self.sections[..self.count] {
            y = s.step(y);
        }
        self.last = y;
        y
    }

    /// Whether the filter has taken a sample yet.
    pub fn started(&self) -> bool {
        self.started
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gain of the filter at `f_hz`, from its steady response to a sine.
    fn gain(order: u32, fc: f64, f_hz: f64) -> f64 {
        let dt = 1e-3;
        let mut f = ButterworthLowPass::new(order, fc, dt);
        let n = 20_000;
        let mut peak: f64 = 0.0;
        for i in 0..n {
            let y = f.step((2.0 * PI * f_hz * i as f64 * dt).sin());
            if i > n / 2 {
                peak = peak.max(y.abs());
            }
        }
        peak
    }

    #[test]
    fn it_passes_dc_and_is_3_db_down_at_the_cutoff() {
        for order in 1..=MAX_ORDER {
            let mut f = ButterworthLowPass::new(order, 25.0, 1e-3);
            let mut y = 0.0;
            for _ in 0..2000 {
                y = f.step(0.7);
            }
            assert!((y - 0.7).abs() < 1e-9, "order {order}: DC {y}");
            let g = gain(order, 25.0, 25.0);
            assert!(
                (g - core::f64::consts::FRAC_1_SQRT_2).abs() < 0.01,
                "order {order}: gain at the cutoff {g}"
            );
        }
    }

    #[test]
    fn higher_orders_roll_off_faster() {
        // n-th order: −20·n dB per decade well above the cutoff.
        let g2 = gain(2, 10.0, 100.0);
        let g4 = gain(4, 10.0, 100.0);
        assert!(g2 < 0.012 && g4 < 2e-4, "{g2} {g4}");
    }

    #[test]
    fn it_starts_settled_and_holds_through_a_missing_sample() {
        let mut f = ButterworthLowPass::new(2, 20.0, 1e-3);
        assert!((f.step(1.5) - 1.5).abs() < 1e-12);
        let y = f.step(f64::NAN);
        assert!((y - 1.5).abs() < 1e-12, "{y}");
        let mut pass = ButterworthLowPass::new(0, 20.0, 1e-3);
        assert_eq!(pass.step(0.3), 0.3);
    }
}
