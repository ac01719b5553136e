//! A role's real-time settings (`[ROLE.rt]`: SCHED_FIFO priority, mlockall, CPU affinity),
//! applied before it reports ready, and what of them was in effect.

use super::*;

/// What a process got of its `[ROLE.rt]` settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RtInEffect {
    /// SCHED_FIFO priority asked for, and whether it is in effect.
    pub priority: Option<u8>,
    pub priority_in_effect: bool,
    pub lock_memory: bool,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    pub pinned: bool,
    /// Spin before blocking on the input, µs (0: none).
    #[serde(default)]
    pub spin_us: u32,
}

impl RtInEffect {
    /// One line: what was asked and what is in effect.
    pub fn describe(&self) -> String {
        let mut parts = vec![];
        if let Some(p) = self.priority {
            parts.push(if self.priority_in_effect {
                format!("SCHED_FIFO {p}")
            } else {
                format!("SCHED_FIFO {p} NOT in effect")
            });
        }
        if self.lock_memory {
            parts.push(if self.memory_locked {
                "memory locked".to_string()
            } else {
                "memory NOT locked".to_string()
            });
        }
        if let Some(c) = self.cpu {
            parts.push(if self.pinned {
                format!("CPU {c}")
            } else {
                format!("CPU {c} NOT pinned")
            });
        }
        if self.spin_us > 0 {
            parts.push(format!("spin {} µs", self.spin_us));
        }
        parts.join(", ")
    }
}

/// Applies `rt` to this process (every thread it starts later inherits it): SCHED_FIFO,
/// mlockall, CPU affinity. What is not permitted is a warning naming the role and what to
/// change; the run goes on without it. `None` when nothing was asked.
pub fn apply_rt(who: &str, rt: &crate::plan::RtConfig) -> Option<RtInEffect> {
    if rt.priority.is_none() && !rt.lock_memory && rt.cpu.is_none() && rt.spin_us == 0 {
        return None;
    }
    let mut got = RtInEffect {
        priority: rt.priority,
        lock_memory: rt.lock_memory,
        cpu: rt.cpu,
        spin_us: rt.spin_us,
        ..Default::default()
    };
    let os_error = std::io::Error::last_os_error;
    if rt.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            got.memory_locked = true;
        } else {
            tracing::warn!(
                "{who}: rt.lock_memory: mlockall failed ({}): needs CAP_IPC_LOCK or a larger `ulimit -l`; running with pageable memory",
                os_error()
            );
        }
    }
    if let Some(cpu) = rt.cpu {
        // SAFETY: cpu_set_t is plain data; CPU_SET writes within it for cpu < CPU_SETSIZE.
        let ok = cpu < libc::CPU_SETSIZE as usize
            && unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
            };
        if ok {
            got.pinned = true;
        } else {
            tracing::warn!(
                "{who}: rt.cpu = {cpu}: cannot pin to it ({}; this machine has {} CPUs, numbered from 0); running unpinned",
                os_error(),
                std::thread::available_parallelism().map_or(0, |n| n.get())
            );
        }
    }
    if let Some(p) = rt.priority {
        let param = libc::sched_param {
            sched_priority: p as libc::c_int,
        };
        // SAFETY: sched_setscheduler on this process with a valid param.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            got.priority_in_effect = true;
        } else {
            tracing::warn!(
                "{who}: rt.priority = {p}: SCHED_FIFO not permitted ({}): needs root, CAP_SYS_NICE or an rtprio limit (`ulimit -r`, /etc/security/limits.conf); running at normal priority",
                os_error()
            );
        }
    }
    Some(got)
}
