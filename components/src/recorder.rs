//! The recorder: writes every control cycle of a running launch to a run log (CSV, the
//! format of `twip_model::runlog`), from what the robot itself sees — the sensor reading
//! converted with the thesis's formulas, the torque command and the motor voltage — never from
//! the simulator's truth, so a recorded desktop run and a converted real-robot log look alike.

use crate::runtime::{
    Context, Emit, FinalReport, InputStats, LOCKSTEP_SIDE_WAIT, Latest, Reactor, run_reactor,
};
use crate::{Error, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use std::io::Write;
use std::time::Duration;
use twip_interfaces::{
    FLAG_FINAL, MotorVoltage, RecordAck, SensorReading, TorqueCommand, limits, topics,
};
use twip_model::params::Params;
use twip_model::runlog::{self, LogRow};
use twip_model::sensors;

/// One run-log row from what the robot sees in cycle k: the reading, the torque commanded
/// and the voltage applied. The one conversion every executor uses (the recorder process and
/// `twip simulate`), so their logs are byte-identical.
pub fn log_row(
    params: &Params,
    t: f64,
    reading: &SensorReading,
    torque_nm: f64,
    voltage_v: f64,
) -> LogRow {
    let s = &params.sensors;
    LogRow {
        t,
        voltage: voltage_v,
        tilt: sensors::tilt_from_accel(s, reading.accel_x_v, reading.accel_y_v),
        tilt_rate: sensors::rate_from_gyro(s, reading.gyro_v),
        encoder_angle: 0.5
            * (sensors::angle_from_counts(s, reading.encoder_counts[0])
                + sensors::angle_from_counts(s, reading.encoder_counts[1])),
        torque_cmd: Some(torque_nm),
        battery_voltage: None,
    }
}

struct RecorderNode<S: Service> {
    out: std::io::BufWriter<std::fs::File>,
    line: String,
    readings: Latest<S, SensorReading>,
    torques: Latest<S, TorqueCommand>,
    params: Params,
    period_s: f64,
    rows: u64,
    missing: u64,
    write_error: Option<String>,
    lockstep: bool,
}

impl<S: Service> Reactor for RecorderNode<S> {
    type In = MotorVoltage;
    /// The acknowledgement of each written row (the harness copies the cycle).
    type Out = RecordAck;
    type Figures = RecorderFigures;
    // The recorder never acts on a missing input.
    const DEADLINE_PERIODS: u32 = 1000;
    // Realtime gives no back-pressure: a deep queue rides out scheduling stalls.
    const INPUT_BUFFER: usize = limits::SUBSCRIBER_MAX_BUFFER;

    fn process(&mut self, v: &MotorVoltage, _out: &mut RecordAck) -> Emit {
        // Watchdog and shutdown samples belong to no new cycle, and the command answering the
        // plant's final state (FLAG_FINAL) is never applied: the run ended before it.
        if v.watchdog != 0 || v.header.origin_ns == 0 || v.header.flags & FLAG_FINAL != 0 {
            return Emit::Skip;
        }
        let k = v.header.cycle;
        // Lockstep waits (briefly) for the reading and command of this cycle; see
        // `Latest::for_cycle_waiting`. Realtime takes what has arrived.
        let wait = if self.lockstep {
            LOCKSTEP_SIDE_WAIT
        } else {
            Duration::ZERO
        };
        let (Some(r), Some(c)) = (
            self.readings.for_cycle_waiting(k, wait).copied(),
            self.torques.for_cycle_waiting(k, wait).copied(),
        ) else {
            self.missing += 1;
            // Acknowledged anyway, so a lockstep plant never waits for a row that cannot be
            // written; the loss is counted and reported.
            return Emit::Publish;
        };
        let row = log_row(
            &self.params,
            k as f64 * self.period_s,
            &r,
            c.torque_nm,
            v.voltage_v[0],
        );
        self.line.clear();
        runlog::write_row(&mut self.line, &row);
        if let Err(e) = self.out.write_all(self.line.as_bytes())
            && self.write_error.is_none()
        {
            tracing::error!("recorder: writing the log failed: {e}");
            self.write_error = Some(e.to_string());
        }
        self.rows += 1;
        Emit::Publish
    }

    fn on_stop(&mut self, _out: &mut RecordAck) -> Emit {
        if let Err(e) = self.out.flush() {
            tracing::error!("recorder: flushing the log failed: {e}");
        }
        Emit::Skip
    }

    fn figures(&self) -> RecorderFigures {
        RecorderFigures {
            recorded_rows: self.rows,
        }
    }

    fn faults(&self) -> u64 {
        self.missing
    }

    fn side_inputs(&self) -> InputStats {
        let mut s = self.readings.stats();
        s.merge(&self.torques.stats());
        s
    }
}

/// The recorder's own figure in its final report.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RecorderFigures {
    /// Rows written to the run log.
    pub recorded_rows: u64,
}

/// The recorder as this crate runs it: a process only (a headless run writes its own log).
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Recorder,
    process: |ctx, rt| crate::runtime::finish(run(ctx), rt),
    in_process: None,
};

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport<RecorderFigures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let file = ctx
        .plan
        .launch
        .recorder
        .file
        .as_deref()
        .map(|f| ctx.plan.resolve_path(f))
        .ok_or_else(|| Error::Config("the recorder needs [recorder] file".into()))?;
    let f = std::fs::File::create(&file).map_err(|e| Error::io(&file, e))?;
    let mut out = std::io::BufWriter::with_capacity(1 << 20, f);
    out.write_all(runlog::header().as_bytes())
        .map_err(|e| Error::io(&file, e))?;
    let node = RecorderNode {
        out,
        line: String::with_capacity(256),
        readings: ctx.latest_deep(topics::SENSOR_READING)?,
        torques: ctx.latest_deep(topics::TORQUE_COMMAND)?,
        params: ctx.plan.params.clone(),
        period_s: ctx.plan.period_s(),
        rows: 0,
        missing: 0,
        write_error: None,
        lockstep: ctx.plan.clock() == crate::plan::Clock::Lockstep,
    };
    run_reactor(ctx, topics::MOTOR_VOLTAGE, Some(topics::RECORD_ACK), node)
}
