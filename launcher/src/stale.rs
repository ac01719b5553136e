//! Leftovers of crashed launches.
//!
//! Every launch puts its iceoryx2 resources under its own prefix `twip<PID>_` (PID of the
//! launcher), so two launches never cross-talk and a crashed one cannot block the next. A
//! launch is dead when its launcher PID is not a running `twip` *and* iceoryx2 reports no
//! live node in its prefix (the launcher's own node lives for the whole run, so a renamed
//! binary, another PID namespace or a reused PID cannot make a live launch look dead). Then
//! iceoryx2's own dead-node cleanup runs inside the prefix, and whatever is left with that
//! prefix (the management segment iceoryx2 keeps even after clean exits, files of nodes
//! killed mid-creation) is removed.

use std::collections::BTreeSet;
use std::path::Path;
use twip_rt::resources::{entries, has_live_node, launcher_alive, resource_dirs};
pub use twip_rt::resources::{remove_dead_nodes, remove_prefix};

pub fn prefix_for(pid: u32) -> String {
    format!("twip{pid}_")
}

/// The run directory of a launch (its plans and `launch.json`).
pub fn run_dir_for(pid: u32) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("twip-{pid}"))
}

/// What `twip ps` reads of a launch before asking its launcher.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LaunchInfo {
    pub pid: u32,
    pub prefix: String,
    pub launch_file: String,
    /// The launch file, its path made absolute (None from a launcher before this field).
    #[serde(default)]
    pub launch_path: Option<std::path::PathBuf>,
    pub clock: String,
    pub rate_hz: f64,
}

pub fn write_launch_info(dir: &Path, plan: &twip_components::plan::Plan) -> std::io::Result<()> {
    let info = LaunchInfo {
        pid: std::process::id(),
        prefix: plan.prefix.clone(),
        launch_file: plan.launch_file.clone(),
        launch_path: std::fs::canonicalize(&plan.launch_file).ok(),
        clock: plan.clock().name().into(),
        rate_hz: plan.launch.run.rate_hz,
    };
    std::fs::write(
        dir.join("launch.json"),
        serde_json::to_string_pretty(&info).expect("launch info serialises"),
    )
}

/// Every launch whose launcher is running, oldest first.
pub fn live_launches() -> Vec<LaunchInfo> {
    let mut found: Vec<LaunchInfo> = entries(&std::env::temp_dir())
        .into_iter()
        .filter_map(|(name, path)| {
            let pid: u32 = name.strip_prefix("twip-")?.parse().ok()?;
            if !launcher_alive(pid) {
                return None;
            }
            let text = std::fs::read_to_string(path.join("launch.json")).ok()?;
            serde_json::from_str(&text).ok()
        })
        .collect();
    found.sort_by_key(|l| l.pid);
    found
}

/// The launcher PID of a resource name `twip<PID>_…`.
fn pid_of(name: &str) -> Option<u32> {
    let rest = name.strip_prefix("twip")?;
    let (digits, _) = rest.split_once('_')?;
    digits.parse().ok()
}

/// Removes the resources of every dead launch; returns how many launches were cleaned.
pub fn clean_dead_launches() -> usize {
    let mut candidates = BTreeSet::new();
    for dir in resource_dirs() {
        for (name, _) in entries(&dir) {
            if let Some(pid) = pid_of(&name)
                && pid != std::process::id()
            {
                candidates.insert(pid);
            }
        }
    }
    let dead: BTreeSet<u32> = candidates
        .into_iter()
        .filter(|&pid| !launcher_alive(pid) && !has_live_node(&prefix_for(pid)))
        .collect();
    for &pid in &dead {
        remove_prefix(&prefix_for(pid));
    }
    // Run directories of launchers that died without removing them (SIGKILL).
    let mut dirs = 0;
    for (name, path) in entries(&std::env::temp_dir()) {
        if let Some(pid) = name
            .strip_prefix("twip-")
            .and_then(|p| p.parse::<u32>().ok())
            && pid != std::process::id()
            && !launcher_alive(pid)
            && (path.join("launch.json").exists() || path.join("plan.json").exists())
            && std::fs::remove_dir_all(&path).is_ok()
            && !dead.contains(&pid)
        {
            dirs += 1;
        }
    }
    dead.len() + dirs
}

/// Removes what twip and its tests leave in the temporary directory when they are killed or
/// are from an older version: the fixed emulated tree `twip-emulated-robot` (launch files
/// before each launch had its own in its run directory), a killed bench's `twip-bench-PID`, a
/// unit test's `twip_…_PID` and an integration test's `twip-test-PID-…` scratch folders (a
/// failed test keeps its folder for a look) whose process is gone. Returns how many went.
pub fn clean_scratch_leftovers() -> usize {
    let mut removed = 0;
    for (name, path) in entries(&std::env::temp_dir()) {
        let dead = if name == "twip-emulated-robot" {
            true
        } else if let Some(pid) = name
            .strip_prefix("twip-bench-")
            .and_then(|p| p.parse().ok())
        {
            !launcher_alive(pid)
        } else if let Some(pid) = scratch_pid(&name) {
            !Path::new(&format!("/proc/{pid}")).exists()
        } else {
            false
        };
        if dead && path.is_dir() && std::fs::remove_dir_all(&path).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// The process of a test's scratch folder: `twip_…_PID` (the unit tests') or
/// `twip-test-PID-…` (the integration tests').
fn scratch_pid(name: &str) -> Option<u32> {
    if let Some(rest) = name.strip_prefix("twip-test-") {
        return rest.split_once('-')?.0.parse().ok();
    }
    name.strip_prefix("twip_")?.rsplit_once('_')?.1.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_scratch_folders_name_their_process() {
        assert_eq!(scratch_pid("twip_pwm_lockstep_slew_13203"), Some(13203));
        assert_eq!(scratch_pid("twip_emu_sys_7"), Some(7));
        assert_eq!(scratch_pid("twip-test-2684-crash"), Some(2684));
        assert_eq!(scratch_pid("twip-test-28195-readme"), Some(28195));
        assert_eq!(scratch_pid("twip_x_y"), None);
        assert_eq!(scratch_pid("twip-4242"), None);
        assert_eq!(scratch_pid("twip-bench-4242"), None);
    }

    #[test]
    fn prefixes_round_trip() {
        assert_eq!(pid_of(&prefix_for(4242)), Some(4242));
        assert_eq!(pid_of("twip4242_abc.global_mgmt"), Some(4242));
        assert_eq!(pid_of("iox2_4242_x"), None);
        assert_eq!(pid_of("twipx_"), None);
    }
}
