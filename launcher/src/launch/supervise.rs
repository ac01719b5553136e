//! Supervision: a child's death (restart, ignore or stop all, the motors at 0 V meanwhile),
//! restarts after their backoff, hung and dead nodes, stopping in order.

use super::*;

impl Launch {
    pub(super) fn reap(&mut self) {
        for idx in 0..self.instances.len() {
            if self.instances[idx].state == State::Exited {
                continue;
            }
            let Some(status) = self.instances[idx].proc.poll_exit() else {
                continue;
            };
            self.instances[idx].state = State::Exited;
            if self.instances[idx].expected_exit {
                continue;
            }
            self.died(idx, status);
        }
    }

    /// The H-bridges off from here, once the motor output is gone (its own drop guard does
    /// not run when it is killed).
    pub(super) fn motor_outputs_off(&self) {
        let m = &self.plan.launch.motor;
        if m.implementation != twip_components::plan::Implementation::Real || m.executable.is_some()
        {
            return;
        }
        if let Some(mut h) = m.hbridge.clone() {
            h.resolve_paths(|p| self.plan.resolve_path(p));
            for e in twip_components::motor::hbridge::force_off(&h) {
                tracing::error!("turning the H-bridges off after the motor output: {e}");
            }
        }
    }

    pub(super) fn died(&mut self, idx: usize, status: ExitStatus) {
        let (role, name) = (self.instances[idx].role, self.instances[idx].name());
        if role == Role::Motor {
            self.motor_outputs_off();
        }
        // The plant ends the run when its duration is up.
        if role == Role::Plant && status.success() && self.plan.launch.run.duration_s.is_some() {
            self.duration_done = true;
            self.outcome.get_or_insert(Outcome::Completed);
            return;
        }
        if let Some(p) = self.pending_ready.iter().position(|p| p.0 == idx) {
            let (_, purpose, _) = self.pending_ready.remove(p);
            if purpose == Purpose::Swap {
                self.swap_failed(format!("{name} exited during start-up ({status})"));
                return;
            }
            if purpose == Purpose::Restart {
                self.slots.get_mut(&role).expect("slot").failed_starts += 1;
            }
        }
        match self.swap.as_ref().map(|j| (j.old, &j.phase)) {
            // The replacement died before the switch: the swap fails, the old one drives on.
            Some((_, Phase::Switching { new, .. })) if *new == idx => {
                self.swap_failed(format!("{name} exited before the switch ({status})"));
                return;
            }
            // The replaced one left at the switch (it retires itself), or died just before:
            // either way its replacement is warm and takes over at once.
            Some((old, Phase::Switching { new, .. })) if old == idx => {
                let new = *new;
                if !status.success() {
                    tracing::warn!(
                        "{name} exited ({status}) before the switch; {} takes over at once",
                        self.instances[new].name()
                    );
                    let topic = graph::output(role).id;
                    let src = (self.instances[old].source, self.instances[new].source);
                    self.board
                        .set(topic, ActiveSource::switching(src.0, src.1, 0));
                }
                self.instances[idx].expected_exit = true;
                self.swap_done();
                return;
            }
            // Nothing to replace any more.
            Some((old, _)) if old == idx => {
                self.swap_failed(format!(
                    "the instance to be replaced, {name}, exited ({status})"
                ));
            }
            _ => {}
        }
        let slot = self.slots.get(&role).expect("slot");
        if slot.active != Some(idx) && slot.dead.is_none() {
            // A standby or replaced instance: nothing depended on it.
            tracing::warn!("{name} (not active) exited ({status})");
            return;
        }
        let sup = *slot.plan.section(role).supervision();
        match sup.on_failure {
            FailurePolicy::StopAll => {
                let why = if role == Role::Motor {
                    format!(
                        "{name} (the motor output, the loop's safety end) exited unexpectedly ({status}); stopping the others"
                    )
                } else {
                    format!("{name} exited unexpectedly ({status}); stopping the others")
                };
                self.outcome.get_or_insert(Outcome::Failed(why));
            }
            FailurePolicy::Ignore => {
                tracing::warn!(
                    "{name} exited unexpectedly ({status}); on_failure = \"ignore\": carrying on without it"
                );
            }
            FailurePolicy::Restart => {
                let slot = self.slots.get_mut(&role).expect("slot");
                if slot.restarts >= sup.max_restarts {
                    self.outcome.get_or_insert(Outcome::Failed(format!(
                        "{name} exited unexpectedly ({status}) after {} restart(s): max_restarts = {} reached; stopping the others",
                        slot.restarts, sup.max_restarts
                    )));
                    return;
                }
                let backoff = sup.backoff_s * 2f64.powi(slot.failed_starts.min(6) as i32);
                tracing::warn!(
                    "{name} exited unexpectedly ({status}); restarting it in {:.0} ms ({} of {})",
                    backoff * 1e3,
                    slot.restarts + 1,
                    sup.max_restarts
                );
                // A restart that dies again still replaces the first one that died.
                let first = slot.dead.clone().unwrap_or(Dead {
                    source: self.instances[idx].source,
                    at: Instant::now(),
                    at_sim_s: f64::NAN,
                    exit: status.to_string(),
                });
                slot.dead = Some(first);
                slot.restart_at = Some(Instant::now() + secs(backoff));
                slot.restarts += 1;
                let sim = self.sim_time_s();
                if let Some(d) = self.slots.get_mut(&role).and_then(|s| s.dead.as_mut())
                    && d.at_sim_s.is_nan()
                {
                    d.at_sim_s = sim;
                }
            }
        }
    }

    pub(super) fn restart_due(&mut self) {
        let now = Instant::now();
        let due: Vec<Role> = self
            .slots
            .iter()
            .filter(|(_, s)| s.restart_at.is_some_and(|t| t <= now))
            .map(|(r, _)| *r)
            .collect();
        for role in due {
            self.slots.get_mut(&role).expect("slot").restart_at = None;
            // The dead instance's ports still occupy its services until its resources go.
            stale::remove_dead_nodes(&self.plan.prefix);
            if let Some(d) = self.slots.get(&role).and_then(|s| s.dead.clone()) {
                self.announce(role, d.source);
            }
            if let Err(e) = self.spawn(role, None, Purpose::Restart) {
                self.outcome
                    .get_or_insert(Outcome::Failed(format!("restarting {}: {e}", role.name())));
            }
        }
    }

    /// A restarted instance is ready: it becomes the active source at once.
    pub(super) fn restarted(&mut self, idx: usize) {
        let (role, source) = (self.instances[idx].role, self.instances[idx].source);
        let slot = self.slots.get_mut(&role).expect("slot");
        let d = slot.dead.take().unwrap_or(Dead {
            source,
            at: Instant::now(),
            at_sim_s: f64::NAN,
            exit: String::new(),
        });
        let dead = d.source;
        slot.active = Some(idx);
        slot.failed_starts = 0;
        self.instances[idx].switched = true;
        let topic = graph::output(role).id;
        self.board
            .set(topic, ActiveSource::switching(dead, source, 0));
        self.resync();
        let rec = RestartRecord {
            role: role.name().into(),
            dead: source_name(dead),
            exit: d.exit,
            new: source_name(source),
            at_s: d.at_sim_s,
            downtime_ms: d.at.elapsed().as_secs_f64() * 1e3,
            zero_volts_after_periods: None,
        };
        tracing::info!(
            "{} replaces {} after {:.0} ms",
            rec.new,
            rec.dead,
            rec.downtime_ms
        );
        self.restarts.push(rec);
    }

    // ---- swaps ----

    /// SIGTERM now; SIGKILL in `progress` if it has not gone after the stop timeout.
    pub(super) fn stop_instance(&mut self, idx: usize) {
        let inst = &mut self.instances[idx];
        inst.expected_exit = true;
        if inst.state == State::Exited {
            return;
        }
        inst.state = State::Stopping;
        inst.stop_sent = Some(Instant::now());
        inst.proc.signal(libc::SIGTERM);
        self.pending_ready.retain(|p| p.0 != idx);
    }

    /// Liveness beyond process exit: a built-in whose status stopped (hung), or whose
    /// iceoryx2 node is dead while its process lives (the program behind a wrapper script
    /// died), is killed; its death then takes the usual way (the pidfd, the policy).
    pub(super) fn liveness(&mut self) {
        if Instant::now() < self.next_liveness {
            return;
        }
        self.next_liveness = Instant::now() + LIVENESS_PERIOD;
        let dead = twip_rt::resources::dead_node_names(&self.plan.prefix);
        let holding = self.plant_holding;
        for i in self
            .instances
            .iter_mut()
            .filter(|i| i.state == State::Running)
        {
            let node = twip_components::runtime::node_name(i.role, i.instance);
            let hung = i.status.is_some_and(|(_, at)| at.elapsed() > HEARTBEAT_TIMEOUT)
                // A lockstep plant holding at the gate waits without a status.
                && !(holding && i.role == Role::Plant);
            let why = if dead.contains(&node) {
                "its iceoryx2 node is dead"
            } else if hung {
                "no status for 5 s: hung"
            } else {
                continue;
            };
            tracing::warn!("{}: {why}; killing it", i.name());
            i.proc.signal(libc::SIGKILL);
        }
    }

    /// Stops everything in order: every motor output first (0 V), the recorder last.
    pub(super) fn stop_all(&mut self) {
        // A swap whose switch was set up has happened (or will have, in the loop's last
        // cycles): record it; one that was not is refused.
        let mut now = self.current_cycle();
        // The plant ran to the duration's cycle; on the robot the launcher's clock ended it,
        // so the sensor's own count says where the loop got to.
        if let Some(d) = self.plan.launch.run.duration_s
            && self.duration_done
            && self.plan.has_role(Role::Plant)
        {
            now = now.max(self.plan.cycle_at(d));
        }
        if let Some(Phase::Switching { switch_cycle, .. }) = self.swap.as_ref().map(|j| &j.phase)
            && now >= *switch_cycle
        {
            self.swap_done();
        }
        if let Some(job) = self.swap.take() {
            let (spec, scheduled, reply) = (job.spec.clone(), job.scheduled, job.reply);
            self.refuse_swap(
                &spec,
                scheduled,
                reply,
                "the launch ended before the swap was done".into(),
            );
        }
        for role in graph::stop_order() {
            for i in self.instances.iter_mut().filter(|i| i.role == role) {
                i.expected_exit = true;
                let name = i.name();
                i.proc.terminate(&name);
                i.state = State::Exited;
            }
        }
        // However the motor output ended (its stop, or a SIGKILL after the stop timeout).
        self.motor_outputs_off();
        for i in &mut self.instances {
            i.proc.join_reader();
        }
    }
}
