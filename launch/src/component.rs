//! `twip component ROLE`: one built-in component in this process (what the launcher starts).

use crate::Failure;
use std::path::Path;
use std::process::ExitCode;
use twip_components::plan::Plan;
use twip_interfaces::Role;

pub fn run(role: &str, plan: &Path, instance: Option<u32>) -> Result<ExitCode, Failure> {
    let Some(role) = Role::from_name(role) else {
        return Err(Failure::bad_input(format!(
            "unknown role `{role}`; allowed: sensor, estimator, controller, motor, plant, recorder"
        )));
    };
    let instance = instance
        .or_else(|| std::env::var("TWIP_INSTANCE").ok()?.parse().ok())
        .unwrap_or(
            twip_interfaces::UNMANAGED_INSTANCE_BASE
                + std::process::id() % twip_interfaces::UNMANAGED_INSTANCE_BASE,
        );
    if instance > twip_interfaces::MAX_INSTANCE {
        return Err(Failure::bad_input(format!(
            "--instance must be 0…{}, got {instance}",
            twip_interfaces::MAX_INSTANCE
        )));
    }
    Plan::read(plan)
        .and_then(|p| twip_components::run_component(role, instance, p, plan))
        .map(|()| ExitCode::SUCCESS)
        .map_err(|e| Failure::failed(e.to_string()))
}
