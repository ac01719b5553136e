//! The final report every component prints at exit (`TWIP_FINAL {json}`), the launcher's
//! summary's source.

use super::*;

/// Printed by every component on stdout at exit, as one line `TWIP_FINAL {json}`: the
/// launcher's summary is built from these (a sample sent just before a publisher's process
/// exits is not reliably received, so the final word goes through the pipe).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FinalReport<F = RoleFigures> {
    pub role: String,
    #[serde(default)]
    pub instance: u32,
    pub pid: u32,
    pub cycles: u64,
    pub missed_deadlines: u64,
    pub seq_gaps: u64,
    pub faults: u64,
    /// Input samples of sources nobody made active, ignored.
    #[serde(default)]
    pub intruders: Vec<IntruderReport>,
    /// Cycles at which this instance became the active source of its output (none for the
    /// instance a launch starts with).
    #[serde(default)]
    pub activations: Vec<u64>,
    /// Latency of this component's outputs since the sensor reading.
    pub latency: LatencySummary,
    /// The real-time settings in effect (None when the role asked for none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rt: Option<RtInEffect>,
    /// Heap allocations after the warm-up (None where they are not counted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steady_allocations: Option<twip_rt::allocations::SteadyAllocations>,
    /// CPU time (user + system) of the process over its life, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// Where a stage's cycle goes (None for the plant and a periodic source).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle_breakdown: Option<CycleBreakdown>,
    /// What only this role reports (its own type in its folder: `MotorFigures`,
    /// `ControllerFigures`, `PlantFigures`, …), beside the harness's figures above.
    #[serde(flatten)]
    pub figures: F,
}

/// The figures of a role that reports none of its own.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct NoFigures {}

/// A role's own figures as the launcher reads them, before it knows the role's type: see
/// [`FinalReport::figures_as`].
pub type RoleFigures = serde_json::Map<String, serde_json::Value>;

impl FinalReport {
    /// The role's own figures as its type; None when they are not there (an external
    /// program's report, a role that is not this one).
    pub fn figures_as<T: serde::de::DeserializeOwned>(&self) -> Option<T> {
        serde_json::from_value(serde_json::Value::Object(self.figures.clone())).ok()
    }
}

impl<F> FinalReport<F> {
    /// The same report with the role's figures replaced.
    pub fn with_figures<G>(self, figures: G) -> FinalReport<G> {
        FinalReport {
            role: self.role,
            instance: self.instance,
            pid: self.pid,
            cycles: self.cycles,
            missed_deadlines: self.missed_deadlines,
            seq_gaps: self.seq_gaps,
            faults: self.faults,
            intruders: self.intruders,
            activations: self.activations,
            latency: self.latency,
            rt: self.rt,
            steady_allocations: self.steady_allocations,
            cpu_s: self.cpu_s,
            cycle_breakdown: self.cycle_breakdown,
            figures,
        }
    }
}

/// An ignored source and how many of its samples were ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IntruderReport {
    pub source: String,
    pub source_id: u32,
    pub samples: u64,
}

pub const FINAL_PREFIX: &str = "TWIP_FINAL ";

pub fn print_final<F: Serialize>(report: &FinalReport<F>) {
    use std::io::Write;
    let line = serde_json::to_string(report).expect("a report always serialises");
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{FINAL_PREFIX}{line}");
    let _ = out.flush();
}

/// A role process's end: its final report, with what the real-time settings did, printed for
/// the launcher.
pub fn finish<F: Serialize>(
    report: crate::Result<FinalReport<F>>,
    rt: Option<RtInEffect>,
) -> crate::Result<()> {
    let mut report = report?;
    report.rt = rt;
    print_final(&report);
    Ok(())
}
