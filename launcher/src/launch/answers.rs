//! What the launcher tells: `twip swap` and `twip ps` answered over the control service, and
//! the live status line.

use super::*;

impl Launch {
    pub(super) fn serve_control(&mut self) {
        while let Some((pending, req)) = self.control.receive() {
            match req {
                Err(e) => self.control.respond(pending, &Response::refused(e)),
                Ok(Request::Ps) => {
                    let body = self.ps();
                    self.control.respond(pending, &Response::ok(body));
                }
                Ok(Request::Swap(spec)) => {
                    if let Some(job) = &self.swap {
                        self.control.respond(
                            pending,
                            &Response::refused(format!(
                                "a swap of the {} is in progress; try again when it is done",
                                job.spec.role.name()
                            )),
                        );
                    } else if self.plan.clock() == Clock::Lockstep
                        && self.next_scheduled < self.plan.launch.swap.len()
                    {
                        self.control.respond(
                            pending,
                            &Response::refused(
                                "this lockstep launch schedules swaps ([[swap]]); a swap by hand \
                                 would make it unrepeatable: add it to the launch file instead",
                            ),
                        );
                    } else {
                        self.begin_swap(spec, None, Some(pending));
                    }
                }
            }
        }
    }

    /// `twip ps`: the launch and every instance.
    pub(super) fn ps(&self) -> serde_json::Value {
        let comps: Vec<serde_json::Value> = self
            .instances
            .iter()
            .enumerate()
            .filter(|(_, i)| i.state != State::Exited)
            .map(|(idx, i)| {
                let slot = self.slots.get(&i.role);
                let s = i.status.map(|(s, _)| s);
                serde_json::json!({
                    "role": i.role.name(),
                    "instance": i.instance,
                    "source": i.name(),
                    "implementation": i.describe,
                    // The component's own PID (a wrapper script's child has another).
                    "pid": s.map(|s| s.pid).unwrap_or(i.proc.pid()),
                    "state": i.state,
                    "active": slot.and_then(|s| s.active) == Some(idx)
                        && (i.switched || s.is_none_or(|s| s.active == 1)),
                    "rate_hz": if i.rate_hz.is_finite() { Some(i.rate_hz) } else { None },
                    "cycles": s.map(|s| s.cycles),
                    "missed_deadlines": s.map(|s| s.missed_deadlines),
                    "restarts": slot.map(|s| s.restarts).unwrap_or(0),
                    "intruder_samples": s.map(|s| s.intruder_samples),
                    "intruder": s.filter(|s| s.intruder_source != 0).map(|s| source_name(s.intruder_source)),
                    "managed": true,
                    "plan": i.plan_path,
                    "up_s": i.started.elapsed().as_secs_f64(),
                })
            })
            .chain(self.unmanaged.iter().filter(|(_, (s, _))| pid_alive(s.pid)).map(|(src, (s, _))| {
                serde_json::json!({
                    "role": split_source(*src).map(|r| r.0.name()).unwrap_or("?"),
                    "instance": s.instance,
                    "source": source_name(*src),
                    "implementation": "started by hand",
                    "pid": s.pid,
                    "state": "running",
                    "active": false,
                    "rate_hz": null,
                    "cycles": s.cycles,
                    "missed_deadlines": s.missed_deadlines,
                    "restarts": 0,
                    "intruder_samples": s.intruder_samples,
                    "intruder": null,
                    "managed": false,
                })
            }))
            .collect();
        let swap = self.swap.as_ref().map(|j| {
            serde_json::json!({
                "role": j.spec.role.name(),
                "phase": match j.phase {
                    Phase::WaitHold => "waiting for the plant at the gate",
                    Phase::Starting { .. } => "starting the new instance",
                    Phase::Switching { .. } => "switching",
                },
            })
        });
        serde_json::json!({
            "pid": std::process::id(),
            "prefix": self.plan.prefix,
            "launch_file": self.plan.launch_file,
            "clock": self.plan.clock().name(),
            "rate_hz": self.plan.launch.run.rate_hz,
            "uptime_s": self.started.elapsed().as_secs_f64(),
            "sim_time_s": self.sim_time_s(),
            "components": comps,
            "swap_in_progress": swap,
            // The newest ten of each (a reply is one fixed-size message).
            "swaps_total": self.swaps.len(),
            "swaps": &self.swaps[self.swaps.len().saturating_sub(10)..],
            "restarts_total": self.restarts.len(),
            "restarts": &self.restarts[self.restarts.len().saturating_sub(10)..],
        })
    }

    // ---- stopping ----

    pub(super) fn progress(&mut self) {
        self.liveness();
        self.restart_due();
        self.swap_progress();
        for i in &mut self.instances {
            if i.state == State::Stopping
                && i.stop_sent
                    .is_some_and(|t| t.elapsed() > crate::child::STOP_TIMEOUT)
            {
                tracing::warn!(
                    "{} did not stop within {:?} of SIGTERM: killing it",
                    i.name(),
                    crate::child::STOP_TIMEOUT
                );
                i.proc.signal(libc::SIGKILL);
                i.stop_sent = None;
            }
        }
        for idx in 0..self.instances.len() {
            if self.instances[idx].state == State::Starting
                && let Some(p) = self.pending_ready.iter().position(|p| p.0 == idx)
                && self.pending_ready[p].1 == Purpose::Restart
                && Instant::now() > self.pending_ready[p].2
            {
                self.pending_ready.remove(p);
                let name = self.instances[idx].name();
                self.outcome.get_or_insert(Outcome::Failed(format!(
                    "the restarted {name} did not report ready in time; stopping the others"
                )));
            }
        }
    }
}
