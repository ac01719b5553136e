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

/// Whether iceoryx2 sees a node of this prefix whose process is alive.
fn has_live_node(prefix: &str) -> bool {
    let Ok(cfg) = iceoryx_config(prefix) else {
        return true;
    };
    let mut alive = false;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        alive |= matches!(state, NodeState::Alive(_) | NodeState::Inaccessible(_));
        CallbackProgression::Continue
    });
    alive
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
