//! The iceoryx2 resources of a launch (everything under its prefix `twip<launcher PID>_`):
//! removing those of dead nodes, or all of them once a launch is over. Used by the launcher,
//! `twip clean`, and the last component of a launch whose launcher was killed.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};

/// iceoryx2 configuration of one launch: all resources carry the launch's prefix.
pub fn iceoryx_config(prefix: &str) -> Result<Config, String> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| format!("invalid iceoryx2 prefix {prefix:?}: {e:?}"))?;
    Ok(cfg)
}

/// The launcher's PID of a launch prefix `twip<PID>_` (none for other prefixes).
pub fn launcher_of(prefix: &str) -> Option<u32> {
    prefix.strip_prefix("twip")?.split_once('_')?.0.parse().ok()
}

const SHM_DIR: &str = "/dev/shm";
/// iceoryx2's default root path (node and service directories).
const ROOT_DIR: &str = "/tmp/iceoryx2";

/// Removes the iceoryx2 resources of the dead nodes of one launch (a killed component's
/// ports, which would otherwise hold their place in every service it used).
pub fn remove_dead_nodes(prefix: &str) -> usize {
    let Ok(cfg) = iceoryx_config(prefix) else {
        return 0;
    };
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    });
    removed
}

/// The names of the nodes of this prefix whose process is gone (iceoryx2's dead-node
/// detection: the node's owner process no longer holds its lock).
pub fn dead_node_names(prefix: &str) -> Vec<String> {
    node_names(prefix, false)
}

/// The names of the nodes of this prefix whose process is alive.
pub fn live_node_names(prefix: &str) -> Vec<String> {
    node_names(prefix, true)
}

fn node_names(prefix: &str, alive: bool) -> Vec<String> {
    let Ok(cfg) = iceoryx_config(prefix) else {
        return vec![];
    };
    let mut names = vec![];
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        let details = match &state {
            NodeState::Alive(v) if alive => v.details().clone(),
            NodeState::Dead(v) if !alive => v.details().clone(),
            _ => None,
        };
        if let Some(d) = details {
            names.push(d.name().as_str().to_string());
        }
        CallbackProgression::Continue
    });
    names
}

/// Whether iceoryx2 sees a node of this prefix whose process is alive.
pub fn has_live_node(prefix: &str) -> bool {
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

pub fn entries(dir: &Path) -> Vec<(String, PathBuf)> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return vec![];
    };
    rd.flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .collect()
}

pub fn resource_dirs() -> [PathBuf; 3] {
    [
        Path::new(SHM_DIR).to_path_buf(),
        Path::new(ROOT_DIR).join("nodes"),
        Path::new(ROOT_DIR).join("services"),
    ]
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

/// Whether a twip launcher with this PID is running (a reused PID of another program counts
/// as dead, and so does a killed launcher its parent has not reaped yet: a zombie).
pub fn launcher_alive(pid: u32) -> bool {
    // /proc/PID/stat is "PID (COMM) STATE …"; COMM may itself contain parentheses.
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            return false;
        };
        let state = stat[close + 1..].trim_start().chars().next();
        &stat[open + 1..close] == "twip" && !matches!(state, Some('Z' | 'X'))
    })
}

/// A component's exit when its launcher is gone (killed): the last one out removes the
/// launch's leftovers (the launcher's dead node, the arbitration board, the run directory
/// with its plans), so a killed launch litters nothing. Components exit at about the same
/// moment on the launcher's death; each waits briefly for the others' nodes to go.
pub fn orphaned_exit(prefix: &str, run_dir: Option<&Path>) {
    for _ in 0..40 {
        if !has_live_node(prefix) {
            remove_prefix(prefix);
            if let Some(dir) = run_dir
                && dir.join("launch.json").exists()
            {
                let _ = std::fs::remove_dir_all(dir);
            }
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A process named `twip` is a live launcher until it is killed, also before its parent
    /// reaps it (a zombie still has a /proc entry and its name).
    /// A folder of this test's, removed when it ends (`twip clean` knows the name).
    struct ScratchDir(PathBuf);

    impl ScratchDir {
        fn new() -> Self {
            let dir = std::env::temp_dir().join(format!("twip_unit_alive_{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            ScratchDir(dir)
        }
    }

    impl Drop for ScratchDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn a_killed_unreaped_launcher_is_dead() {
        let dir = ScratchDir::new();
        let exe = dir.0.join("twip");
        std::fs::copy("/bin/sleep", &exe).unwrap();
        let mut child = std::process::Command::new(&exe).arg("30").spawn().unwrap();
        let pid = child.id();
        assert!(launcher_alive(pid));
        // SAFETY: a signal to our own child.
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        let zombie = (0..200).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(5));
            std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| s.contains(") Z"))
        });
        assert!(zombie, "the killed child should linger unreaped");
        assert!(!launcher_alive(pid));
        child.wait().unwrap();
        assert!(!launcher_alive(pid));
    }
}
