//! Sensor acquisition process. The mock wakes on the plant's true state; the real sensor
//! (driver `iio`) starts each cycle itself, reading its devices on absolute deadlines, and
//! publishes raw readings; in lockstep it reads the devices the plant emulates when the
//! plant's state says they hold the cycle's values.

use super::iio::IioImuCounterEncoders;
use super::{SensorFigures, SensorStage};
use crate::plan::{Clock, Implementation, SensorDriverKind};
use crate::runtime::{Context, Emit, FinalReport, Reactor, Source, run_reactor, run_source};
use crate::{Error, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{FLAG_FAULT, PlantState, SensorReading, topics};

struct SensorNode(SensorStage);

impl Reactor for SensorNode {
    type In = PlantState;
    type Out = SensorReading;
    type Figures = SensorFigures;
    const ORIGINATES: bool = true;

    fn process(&mut self, truth: &PlantState, out: &mut SensorReading) -> Emit {
        self.0.acquire(truth, out);
        Emit::Publish
    }
}

/// The robot's sensors, read every period on the sensor's own clock.
struct DeviceSensor {
    devices: IioImuCounterEncoders,
    errors: u64,
    faulty: u64,
}

impl DeviceSensor {
    fn read(&mut self, out: &mut SensorReading) -> Emit {
        if let Err(e) = self.devices.read(out) {
            // A failing device fails every period: one line, not a thousand a second.
            if self.errors == 0 {
                tracing::error!("sensor: {e}");
            }
            self.errors += 1;
        }
        if out.header.flags & FLAG_FAULT != 0 {
            self.faulty += 1;
        }
        // A faulty sample goes out flagged (its values the last good ones): the estimator
        // predicts through it and the safety envelope counts it.
        Emit::Publish
    }
}

impl Source for DeviceSensor {
    type Out = SensorReading;
    type Figures = SensorFigures;

    fn produce(&mut self, _cycle: u64, out: &mut SensorReading) -> Emit {
        self.read(out)
    }

    fn figures(&self) -> SensorFigures {
        SensorFigures {
            encoders: self.devices.encoders_counted(),
        }
    }

    fn faults(&self) -> u64 {
        self.faulty
    }
}

/// In lockstep, the devices are the plant's emulation (`[plant] emulate_devices`): the
/// sensor reads them when the plant's state says they hold the cycle's values, and ignores
/// the state itself.
impl Reactor for DeviceSensor {
    type In = PlantState;
    type Out = SensorReading;
    type Figures = SensorFigures;
    const ORIGINATES: bool = true;

    fn process(&mut self, _emulated: &PlantState, out: &mut SensorReading) -> Emit {
        self.read(out)
    }

    fn figures(&self) -> SensorFigures {
        SensorFigures {
            encoders: self.devices.encoders_counted(),
        }
    }

    fn faults(&self) -> u64 {
        self.faulty
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport<SensorFigures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let cfg = &ctx.plan.launch.sensor;
    if cfg.implementation == Implementation::Real && cfg.driver_kind() == SensorDriverKind::Iio {
        let (Some(mut imu), Some(mut enc)) = (cfg.iio.clone(), cfg.encoders.clone()) else {
            return Err(Error::Config(
                "sensor: driver \"iio\" needs [sensor.iio] and [sensor.encoders]".into(),
            ));
        };
        imu.iio_root = ctx.plan.resolve_path(&imu.iio_root);
        enc.counter_root = ctx.plan.resolve_path(&enc.counter_root);
        let sensor = DeviceSensor {
            devices: IioImuCounterEncoders::open(&imu, &enc)?,
            errors: 0,
            faulty: 0,
        };
        return match ctx.plan.clock() {
            Clock::Realtime => run_source(ctx, topics::SENSOR_READING, sensor),
            Clock::Lockstep => run_reactor(
                ctx,
                topics::PLANT_STATE,
                Some(topics::SENSOR_READING),
                sensor,
            ),
        };
    }
    let stage = SensorStage::from_plan(&ctx.plan)?;
    run_reactor(
        ctx,
        topics::PLANT_STATE,
        Some(topics::SENSOR_READING),
        SensorNode(stage),
    )
}
