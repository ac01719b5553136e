//! Swaps, make before break: the new instance started and warmed up, the board naming it
//! from a switch cycle on, the old one stopped; in lockstep, the plant held at its gate
//! meanwhile.

use super::*;

impl Launch {
    /// A swap's plan against the role's current configuration; the reasons it cannot be done.
    pub(super) fn check_swap(&self, sw: &SwapConfig) -> Result<(Plan, usize), String> {
        let slot = self
            .slots
            .get(&sw.role)
            .ok_or_else(|| format!("this launch has no {}", sw.role.name()))?;
        let plan = slot.plan.with_swap(sw)?;
        let old = slot
            .active
            .filter(|&i| self.instances[i].state == State::Running)
            .ok_or_else(|| {
                format!(
                    "{} has no running instance to replace (restarting or gone)",
                    sw.role.name()
                )
            })?;
        Ok((plan, old))
    }

    pub(super) fn begin_swap(
        &mut self,
        spec: SwapConfig,
        scheduled: Option<usize>,
        reply: Option<Pending>,
    ) {
        let (plan, old) = match self.check_swap(&spec) {
            Ok(x) => x,
            Err(e) => {
                self.refuse_swap(&spec, scheduled, reply, e);
                return;
            }
        };
        let at_cycle = scheduled.map(|_| self.plan.cycle_at(spec.at_s));
        let job = SwapJob {
            warmup_cycles: self.plan.cycles_of(spec.warmup_s),
            spec,
            plan,
            old,
            scheduled,
            at_cycle,
            requested: Instant::now(),
            requested_sim_s: self.sim_time_s(),
            ready_after: None,
            switch_after: None,
            reply,
            phase: Phase::WaitHold,
        };
        self.swap = Some(job);
        match self.plan.clock() {
            Clock::Lockstep => {
                if scheduled.is_none() {
                    // Hold the plant at its next cycle.
                    self.set_gate(0);
                }
                if self.plant_holding {
                    self.swap_at_hold();
                }
            }
            Clock::Realtime => self.swap_spawn(),
        }
    }

    pub(super) fn swap_spawn(&mut self) {
        let Some(job) = self.swap.as_ref() else {
            return;
        };
        let (role, plan) = (job.spec.role, job.plan.clone());
        let old_src = self.instances[job.old].source;
        if self.plan.clock() == Clock::Lockstep {
            // The loop stands still from here until the switch is set up.
            self.swap.as_mut().expect("job").requested = Instant::now();
        }
        // The new instance is a party of the topic from its first sample (superseded until
        // the switch, not an intruder).
        self.announce(role, old_src);
        match self.spawn(role, Some(&plan), Purpose::Swap) {
            Ok(new) => {
                self.swap.as_mut().expect("job").phase = Phase::Starting { new };
            }
            Err(e) => self.swap_failed(e),
        }
    }

    /// Lockstep: the plant holds; the new instance starts now, before the warm-up's first cycle.
    pub(super) fn swap_at_hold(&mut self) {
        if matches!(self.swap.as_ref().map(|j| &j.phase), Some(Phase::WaitHold)) {
            self.swap_spawn();
        }
    }

    pub(super) fn swap_ready(&mut self, new: usize) {
        let now_cycle = self.current_cycle();
        let margin = self.plan.cycles_of(SWITCH_MARGIN_S);
        let lockstep = self.plan.clock() == Clock::Lockstep;
        let Some(job) = self.swap.as_mut() else {
            return;
        };
        job.ready_after = Some(job.requested.elapsed());
        // Lockstep: the plant holds before publishing `now_cycle`, so the warm-up covers
        // exactly [now_cycle, switch). Realtime: the loop runs on; keep a margin.
        let earliest = if lockstep {
            now_cycle + job.warmup_cycles
        } else {
            now_cycle + job.warmup_cycles + margin
        };
        let switch_cycle = match job.at_cycle {
            Some(k) if k >= earliest || lockstep => k,
            _ => earliest,
        };
        let (old_src, new_src) = (self.instances[job.old].source, self.instances[new].source);
        job.phase = Phase::Switching { new, switch_cycle };
        if !lockstep {
            // The loop reaches the switch cycle this long after now.
            let ahead = switch_cycle.saturating_sub(now_cycle) as f64 * self.plan.period_s();
            job.switch_after = Some(job.requested.elapsed() + secs(ahead));
        }
        let role = job.spec.role;
        // The old instance stays the active one (its death is a death) until the loop
        // reaches the switch; then it retires by itself and the new one takes the slot.
        let topic = graph::output(role).id;
        self.board.set(
            topic,
            ActiveSource::switching(old_src, new_src, switch_cycle),
        );
        if lockstep {
            self.reopen_gate();
        }
    }

    /// Names the role's next instance as the second party of its topic, switching never
    /// (until the launcher sets the cycle), next to `current`.
    pub(super) fn announce(&mut self, role: Role, current: u32) {
        let next = role.source_id(self.slots.get(&role).map(|s| s.next_instance).unwrap_or(0));
        let topic = graph::output(role).id;
        self.board
            .set(topic, ActiveSource::switching(current, next, u64::MAX));
    }

    /// Lockstep: the plant may run on to the next scheduled swap's gate (or to the end).
    pub(super) fn reopen_gate(&mut self) {
        let next = self
            .plan
            .launch
            .swap
            .get(self.next_scheduled)
            .map(|sw| gate_before(&self.plan, sw));
        self.set_gate(next.unwrap_or(u64::MAX));
    }

    pub(super) fn set_gate(&mut self, through: u64) {
        self.plant_holding = false;
        let gate = self.board.get(GATE_KEY);
        self.board.set(
            GATE_KEY,
            ActiveSource {
                switch_cycle: through,
                ..gate
            },
        );
    }

    /// Lockstep: asks the plant to publish its current state again (its `before` field is a
    /// counter): a restarted component has just become active and missed it.
    pub(super) fn resync(&mut self) {
        if self.plan.clock() == Clock::Lockstep {
            let gate = self.board.get(GATE_KEY);
            self.board.set(
                GATE_KEY,
                ActiveSource {
                    before: gate.before.wrapping_add(1),
                    ..gate
                },
            );
        }
    }

    pub(super) fn swap_progress(&mut self) {
        if self.plant_holding {
            // Holding means the loop passed every switch before this gate.
            if let Some(Phase::Switching { .. }) = self.swap.as_ref().map(|j| &j.phase) {
                self.swap_done();
            }
            self.swap_at_hold();
        }
        let now_cycle = self.current_cycle();
        match self.swap.as_ref().map(|j| &j.phase) {
            Some(Phase::Switching { switch_cycle, .. }) if now_cycle > *switch_cycle + 1 => {
                self.swap_done()
            }
            Some(Phase::Starting { new }) => {
                let new = *new;
                if let Some(p) = self.pending_ready.iter().position(|p| p.0 == new)
                    && Instant::now() > self.pending_ready[p].2
                {
                    self.pending_ready.remove(p);
                    self.swap_failed(format!(
                        "{} did not report ready within {:.0} s",
                        self.instances[new].name(),
                        self.swap
                            .as_ref()
                            .expect("job")
                            .plan
                            .section(self.instances[new].role)
                            .supervision()
                            .ready_timeout_s
                    ));
                }
            }
            _ => {}
        }
        if self.swap.is_none() && self.outcome.is_none() {
            self.scheduled_swaps();
        }
    }

    pub(super) fn scheduled_swaps(&mut self) {
        let Some(sw) = self.plan.launch.swap.get(self.next_scheduled).cloned() else {
            return;
        };
        let start = match self.plan.clock() {
            // The plant holds at the gate; the job waits for it.
            Clock::Lockstep => true,
            Clock::Realtime => self.sim_time_s() >= sw.at_s - sw.warmup_s - SCHEDULED_LEAD_S,
        };
        if start {
            let i = self.next_scheduled;
            self.next_scheduled += 1;
            self.begin_swap(sw, Some(i), None);
        }
    }

    /// The switch cycle has passed: the old instance goes.
    pub(super) fn swap_done(&mut self) {
        let Some(mut job) = self.swap.take() else {
            return;
        };
        let Phase::Switching { new, switch_cycle } = job.phase else {
            self.swap = Some(job);
            return;
        };
        let role = job.spec.role;
        let old = job.old;
        let slot = self.slots.get_mut(&role).expect("slot");
        slot.plan = job.plan.clone();
        slot.active = Some(new);
        self.instances[new].switched = true;
        // A built-in has retired already; an external program is stopped.
        self.stop_instance(old);
        let rec = SwapRecord {
            role: role.name().into(),
            from: format!(
                "{} {}",
                self.instances[old].name(),
                self.instances[old].describe
            ),
            to: format!(
                "{} {}",
                self.instances[new].name(),
                self.instances[new].describe
            ),
            scheduled_at_s: job.scheduled.map(|_| job.spec.at_s),
            requested_at_s: job.requested_sim_s,
            switch_cycle: Some(switch_cycle),
            ready_ms: job.ready_after.map(|d| d.as_secs_f64() * 1e3),
            switch_ms: job.switch_after.map(|d| d.as_secs_f64() * 1e3),
            ..Default::default()
        };
        tracing::info!(
            "swap {}: {} → {} at cycle {switch_cycle}",
            rec.role,
            rec.from,
            rec.to,
        );
        if let Some(reply) = job.reply.take() {
            self.control.respond(
                reply,
                &Response::ok(serde_json::to_value(&rec).expect("records serialise")),
            );
        }
        self.swaps.push(rec);
    }

    pub(super) fn swap_failed(&mut self, why: String) {
        let Some(mut job) = self.swap.take() else {
            return;
        };
        if let Phase::Starting { new } | Phase::Switching { new, .. } = job.phase {
            self.stop_instance(new);
        }
        // The old instance alone again, as before the swap was asked for.
        let topic = graph::output(job.spec.role).id;
        self.board
            .set(topic, ActiveSource::only(self.instances[job.old].source));
        if self.plan.clock() == Clock::Lockstep {
            // Let the plant go on as if nothing had been asked.
            self.reopen_gate();
        }
        let reply = job.reply.take();
        let (spec, scheduled) = (job.spec.clone(), job.scheduled);
        self.refuse_swap(&spec, scheduled, reply, why);
    }

    pub(super) fn refuse_swap(
        &mut self,
        spec: &SwapConfig,
        scheduled: Option<usize>,
        reply: Option<Pending>,
        why: String,
    ) {
        if self.plan.clock() == Clock::Lockstep && scheduled.is_some() {
            // The plant waits at this swap's gate: let it go on to the next one.
            self.reopen_gate();
        }
        // The run goes on as it was; the summary lists the refusal.
        match scheduled {
            Some(i) => tracing::warn!(
                "[[swap]] #{} ({} at {} s) refused: {why}; the run goes on without it",
                i + 1,
                spec.role.name(),
                spec.at_s
            ),
            None => tracing::warn!("swap of the {} refused: {why}", spec.role.name()),
        }
        self.swaps.push(SwapRecord {
            role: spec.role.name().into(),
            requested_at_s: self.sim_time_s(),
            scheduled_at_s: scheduled.map(|_| spec.at_s),
            refused: Some(why.clone()),
            ..Default::default()
        });
        if let Some(reply) = reply {
            self.control.respond(reply, &Response::refused(why));
        }
    }

    // ---- control requests ----
}
