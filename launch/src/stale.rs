//! Leftovers of crashed launches.
//!
//! Every launch puts its iceoryx2 resources under its own prefix `twip<PID>_` (PID of the
//! launcher), so two launches never cross-talk and a crashed one cannot block the next. A
//! launch whose launcher is gone is dead: first iceoryx2's own dead-node cleanup runs inside
//! its prefix, then whatever is left with that prefix (the management segment that iceoryx2
//! keeps even after clean exits, files of nodes killed mid-creation) is removed.

use iceoryx2::prelude::*;
use std::collections::BTreeSet;
use std::path::Path;
use twip_components::runtime::iceoryx_config;

const SHM_DIR: &str = "/dev/shm";
/// iceoryx2's default root path (node and service directories).
const ROOT_DIR: &str = "/tmp/iceoryx2";

pub fn prefix_for(pid: u32) -> String {
    format!("twip{pid}_")
}

/// The launcher PID of a resource name `twip<PID>_…`.
fn pid_of(name: &str) -> Option<u32> {
    let rest = name.strip_prefix("twip")?;
    let (digits, _) = rest.split_once('_')?;
    digits.parse().ok()
}

/// Whether a twip launcher with this PID is running (a reused PID of another program counts
/// as dead).
fn launcher_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .map(|c| c.trim() == "twip")
        .unwrap_or(false)
}

fn entries(dir: &Path) -> Vec<(String, std::path::PathBuf)> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return vec![];
    };
    rd.flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .collect()
}

fn resource_dirs() -> [std::path::PathBuf; 3] {
    [
        Path::new(SHM_DIR).to_path_buf(),
        Path::new(ROOT_DIR).join("nodes"),
        Path::new(ROOT_DIR).join("services"),
    ]
}

/// Removes the resources of every dead launch; returns how many launches were cleaned.
pub fn clean_dead_launches() -> usize {
    let mut dead = BTreeSet::new();
    for dir in resource_dirs() {
        for (name, _) in entries(&dir) {
            if let Some(pid) = pid_of(&name)
                && pid != std::process::id()
                && !launcher_alive(pid)
            {
                dead.insert(pid);
            }
        }
    }
    for &pid in &dead {
        remove_prefix(&prefix_for(pid));
    }
    dead.len()
}

/// Removes every iceoryx2 resource of one launch's prefix (its processes must be gone).
pub fn remove_prefix(prefix: &str) {
    {
        if let Ok(cfg) = iceoryx_config(prefix) {
            let _ = Node::<ipc::Service>::list(&cfg, |state| {
                if let NodeState::Dead(view) = state {
                    let _ = view.try_remove_stale_resources();
                }
                CallbackProgression::Continue
            });
        }
        for dir in resource_dirs() {
            for (name, path) in entries(&dir) {
                if name.starts_with(prefix) {
                    let _ = if path.is_dir() {
                        std::fs::remove_dir_all(&path)
                    } else {
                        std::fs::remove_file(&path)
                    };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_round_trip() {
        assert_eq!(pid_of(&prefix_for(4242)), Some(4242));
        assert_eq!(pid_of("twip4242_abc.global_mgmt"), Some(4242));
        assert_eq!(pid_of("iox2_4242_x"), None);
        assert_eq!(pid_of("twipx_"), None);
    }
}
