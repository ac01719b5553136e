//! One stage process of the chain (`twip bench-hop`): the source paces samples at the rate,
//! each middle stage forwards what it receives, the sink measures.
//!
//! The header of every payload (the first [`HEAD`] bytes, little-endian):
//! `seq` u64, `origin_ns` u64 (when the source woke for it), `send_ns` u64 (when this hop's
//! sender stamped it, after filling the payload), then five u32 slots in ns: the latency of
//! hop 0, the work of stage 1, the latency of hop 1, the work of stage 2, and one unused (the
//! last hop's latency is the sink's own measurement). The sink adds its own hop and has the
//! whole breakdown of every sample.

use crate::link::{self, Endpoint, HEAD, Rx, Transport, Tx};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;
use twip_rt::clock::{monotonic_ns, sleep_until};
use twip_rt::latency::{LatencyHistogram, LatencySummary};

/// The `seq` of the end marker (sent a few times after the last sample: UDP may lose one).
pub const END: u64 = u64::MAX;
/// Most stages a chain has (the slots of the header).
pub const MAX_STAGES: usize = 4;

/// What one stage process is told (as JSON on its command line).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HopConfig {
    pub transport: Transport,
    /// 0 is the source, `stages - 1` the sink.
    pub stage: usize,
    pub stages: usize,
    /// Payload of each hop (stage k to k + 1), bytes.
    pub sizes: Vec<usize>,
    pub rate_hz: f64,
    pub samples: u64,
    /// The first samples are sent and counted but left out of the latencies.
    pub warmup: u64,
    /// `Iox2Poll`: how long a receiver spins before it blocks, µs.
    pub spin_us: u64,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// A directory of the run (Unix socket paths).
    pub dir: PathBuf,
    /// Where the next stage receives (set for every stage but the sink).
    pub downstream: Option<Endpoint>,
}

/// A latency distribution: its percentiles and its curve for a plot.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Distribution {
    pub summary: LatencySummary,
    /// (quantile, ns) from 0.001 to the maximum, for a distribution plot.
    pub curve: Vec<(f64, u64)>,
}

impl Distribution {
    pub fn of(h: &LatencyHistogram) -> Distribution {
        let mut curve = vec![];
        // Denser towards the tail, where the transports differ.
        for k in 0..=60 {
            let q = 1.0 - 10f64.powf(-(k as f64) / 15.0);
            if h.count() > 0 && q >= 0.001 {
                curve.push((q, h.quantile(q)));
            }
        }
        if h.count() > 0 {
            curve.push((1.0, h.summary().max_ns));
        }
        Distribution {
            summary: h.summary(),
            curve,
        }
    }
}

/// What one stage reports when it ends (the last line of its stdout).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct HopResult {
    pub stage: usize,
    /// Samples sent (source: those the transport took), excluding end markers.
    pub sent: u64,
    /// Samples the transport refused at this sender (UDP with a full buffer).
    pub send_drops: u64,
    pub received: u64,
    /// Samples missing in the received `seq` (lost on this hop or before it).
    pub gaps: u64,
    pub out_of_order: u64,
    /// Samples of the wrong length or with a body that is not its pattern.
    pub corrupt: u64,
    /// Source: wake-ups more than one period late.
    pub late_wakeups: u64,
    /// CPU time of the process while it ran the chain, s.
    pub cpu_s: f64,
    pub wall_s: f64,
    pub interrupted: bool,
    /// Sink only: source wake-up to the sink's receipt.
    pub end_to_end: Option<Distribution>,
    /// Sink only: each hop, sender's stamp to receipt (wake-up included).
    pub hops: Vec<Distribution>,
    /// Sink only: each stage's work, wake-up (source) or receipt (others) to its send
    /// stamp. Index 0 is the source's (filling the payload).
    pub work: Vec<Distribution>,
}

/// Whether this stage was asked to stop (SIGINT/SIGTERM: twip's one termination flag).
pub(crate) fn stopped() -> bool {
    twip_rt::signals::termination_requested()
}

struct Header {
    seq: u64,
    origin_ns: u64,
    send_ns: u64,
    slots: [u32; 5],
}

impl Header {
    fn read(b: &[u8]) -> Option<Header> {
        if b.len() < HEAD {
            return None;
        }
        let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        let mut slots = [0u32; 5];
        for (k, s) in slots.iter_mut().enumerate() {
            let i = 24 + 4 * k;
            *s = u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        }
        Some(Header {
            seq: u64_at(0),
            origin_ns: u64_at(8),
            send_ns: u64_at(16),
            slots,
        })
    }

    fn write(&self) -> [u8; HEAD] {
        let mut b = [0u8; HEAD];
        b[0..8].copy_from_slice(&self.seq.to_le_bytes());
        b[8..16].copy_from_slice(&self.origin_ns.to_le_bytes());
        b[16..24].copy_from_slice(&self.send_ns.to_le_bytes());
        for (k, s) in self.slots.iter().enumerate() {
            let i = 24 + 4 * k;
            b[i..i + 4].copy_from_slice(&s.to_le_bytes());
        }
        b
    }
}

/// The body of sample `seq` is its pattern (three places looked at: the start, the middle and
/// the end of the body, so a large payload costs the receiver no full read).
fn body_intact(b: &[u8], seq: u64) -> bool {
    if b.len() <= HEAD {
        return true;
    }
    let seed = seq as u8;
    [HEAD, (HEAD + b.len()) / 2, b.len() - 1]
        .iter()
        .all(|&i| b[i] == link::pattern(seed, i))
}

fn ns32(ns: u64) -> u32 {
    ns.min(u32::MAX as u64) as u32
}

/// Checks a configuration before anything is opened.
pub fn validate(c: &HopConfig) -> Result<(), String> {
    if !(2..=MAX_STAGES).contains(&c.stages) || c.stage >= c.stages {
        return Err(format!(
            "stage {} of {}: a chain has 2 to {MAX_STAGES} stages",
            c.stage, c.stages
        ));
    }
    if c.sizes.len() != c.stages - 1 {
        return Err(format!(
            "{} payload sizes for {} hops",
            c.sizes.len(),
            c.stages - 1
        ));
    }
    for &s in &c.sizes {
        if s < HEAD {
            return Err(format!("a payload of {s} B: at least {HEAD} B"));
        }
        if let Some(max) = c.transport.max_payload()
            && s > max
        {
            return Err(format!(
                "a payload of {s} B over {}: at most {max} B",
                c.transport.name()
            ));
        }
    }
    if !(c.rate_hz.is_finite() && c.rate_hz > 0.0 && c.rate_hz <= 100_000.0) {
        return Err(format!("rate {} Hz: 0 < rate ≤ 100 000", c.rate_hz));
    }
    Ok(())
}

/// Runs one stage. `ready` gets this stage's receiving endpoint once it can receive (the
/// driver then starts the stage before it); the result is what it measured.
pub fn run(c: &HopConfig, ready: &mut dyn FnMut(&Endpoint)) -> Result<HopResult, String> {
    validate(c)?;
    twip_rt::signals::catch_termination();
    // The bench killed: end too (SIGTERM is a stop: this stage reports to nobody and exits).
    // SAFETY: prctl with an integer signal number.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    let node = match c.transport {
        Transport::Iox2Event | Transport::Iox2Poll => {
            let cfg = twip_rt::resources::iceoryx_config(&c.prefix).map_err(|e| e.to_string())?;
            Some(
                iceoryx2::prelude::NodeBuilder::new()
                    .config(&cfg)
                    .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
                    .create::<iceoryx2::prelude::ipc::Service>()
                    .map_err(|e| format!("creating the iceoryx2 node: {e:?}"))?,
            )
        }
        _ => None,
    };
    let spin = match c.transport {
        Transport::Iox2Poll => Duration::from_micros(c.spin_us),
        _ => Duration::ZERO,
    };
    // Receive first (it must exist before its sender starts), then connect the sender.
    let (mut rx, endpoint): (Option<Box<dyn Rx>>, Endpoint) = if c.stage == 0 {
        (None, Endpoint::Iox2)
    } else {
        let hop = c.stage - 1;
        let len = c.sizes[hop];
        match c.transport {
            Transport::Iox2Event | Transport::Iox2Poll => (
                Some(Box::new(link::Iox2Rx::new(
                    node.as_ref().expect("an iceoryx2 node"),
                    hop,
                    spin,
                )?)),
                Endpoint::Iox2,
            ),
            Transport::Unix => {
                let r = link::UnixRx::bind(c.dir.join(format!("hop{hop}.sock")), len)?;
                let e = r.endpoint();
                (Some(Box::new(r)), e)
            }
            Transport::Udp => {
                let r = link::UdpRx::bind(len)?;
                let e = r.endpoint()?;
                (Some(Box::new(r)), e)
            }
        }
    };
    let mut tx: Option<Box<dyn Tx>> = if c.stage + 1 < c.stages {
        let hop = c.stage;
        let len = c.sizes[hop];
        Some(match (c.transport, &c.downstream) {
            (Transport::Iox2Event | Transport::Iox2Poll, _) => Box::new(link::Iox2Tx::new(
                node.as_ref().expect("an iceoryx2 node"),
                hop,
                len,
            )?),
            (Transport::Unix, Some(Endpoint::Unix(p))) => Box::new(link::UnixTx::connect(p, len)?),
            (Transport::Udp, Some(Endpoint::Udp(port))) => {
                Box::new(link::UdpTx::connect(*port, len)?)
            }
            (t, d) => {
                return Err(format!(
                    "stage {} over {}: no usable downstream endpoint ({d:?})",
                    c.stage,
                    t.name()
                ));
            }
        })
    } else {
        None
    };
    ready(&endpoint);
    if let Some(rx) = rx.as_mut() {
        rx.accept(Duration::from_secs(20))?;
    }

    let mut r = HopResult {
        stage: c.stage,
        ..Default::default()
    };
    let cpu0 = twip_rt::clock::process_cpu_s();
    let wall0 = monotonic_ns();
    match (rx.as_mut(), tx.as_mut()) {
        (None, Some(tx)) => source(c, tx.as_mut(), &mut r)?,
        (Some(rx), tx) => relay(c, rx.as_mut(), tx, &mut r)?,
        (None, None) => unreachable!("validated: at least two stages"),
    }
    r.cpu_s = twip_rt::clock::process_cpu_s() - cpu0;
    r.wall_s = (monotonic_ns() - wall0) as f64 * 1e-9;
    r.interrupted = stopped();
    Ok(r)
}

fn source(c: &HopConfig, tx: &mut dyn Tx, r: &mut HopResult) -> Result<(), String> {
    let period = (1e9 / c.rate_hz) as u64;
    // A moment for the last-started stages to sit in their first wait.
    let t0 = monotonic_ns() + 20_000_000;
    for seq in 0..c.samples {
        let deadline = t0 + seq * period;
        sleep_until(deadline);
        if stopped() {
            break;
        }
        let origin_ns = monotonic_ns();
        if origin_ns > deadline + period {
            r.late_wakeups += 1;
        }
        let sent = tx.send(c.sizes[0], seq as u8, &mut || {
            Header {
                seq,
                origin_ns,
                send_ns: monotonic_ns(),
                slots: [0; 5],
            }
            .write()
        })?;
        if sent {
            r.sent += 1;
        } else {
            r.send_drops += 1;
        }
    }
    end_markers(tx, c.sizes[0], r.sent + r.send_drops)
}

/// The receiver ends on the first marker it gets and may be gone for the next ones: a failed
/// send here is no error. A marker carries how many samples the source sent (`seq` 0 to
/// that, exclusive; [`END`] when not known), in its `origin_ns`.
fn end_markers(tx: &mut dyn Tx, len: usize, count: u64) -> Result<(), String> {
    for _ in 0..3 {
        std::thread::sleep(Duration::from_millis(10));
        let _ = tx.send(len, 0, &mut || {
            Header {
                seq: END,
                origin_ns: count,
                send_ns: 0,
                slots: [0; 5],
            }
            .write()
        });
    }
    Ok(())
}

struct SinkHistograms {
    end_to_end: LatencyHistogram,
    hops: Vec<LatencyHistogram>,
    work: Vec<LatencyHistogram>,
}

fn relay(
    c: &HopConfig,
    rx: &mut dyn Rx,
    mut tx: Option<&mut Box<dyn Tx>>,
    r: &mut HopResult,
) -> Result<(), String> {
    let hop_in = c.stage - 1;
    let len_in = c.sizes[hop_in];
    let hops = c.stages - 1;
    let mut h = (tx.is_none()).then(|| SinkHistograms {
        end_to_end: LatencyHistogram::new(),
        hops: (0..hops).map(|_| LatencyHistogram::new()).collect(),
        work: (0..hops).map(|_| LatencyHistogram::new()).collect(),
    });
    let period_ns = 1e9 / c.rate_hz;
    // The source starts about 20 ms after the last stage is ready; allow for a slow start.
    let mut idle_limit = Duration::from_secs(10);
    let mut last_seen = monotonic_ns();
    let mut last_seq: Option<u64> = None;
    let mut ended = false;
    // What the source's end marker says it sent.
    let mut end_count: Option<u64> = None;
    let mut err: Option<String> = None;
    while !ended && !stopped() {
        let mut on = |b: &[u8], t: u64| {
            let Some(head) = Header::read(b) else {
                r.corrupt += 1;
                return;
            };
            if head.seq == END {
                ended = true;
                end_count = (head.origin_ns != END).then_some(head.origin_ns);
                return;
            }
            r.received += 1;
            if b.len() != len_in || !body_intact(b, head.seq) {
                r.corrupt += 1;
            }
            match last_seq {
                Some(l) if head.seq <= l => {
                    // Late, not lost: it fills a gap counted when a later one came first.
                    r.out_of_order += 1;
                    r.gaps = r.gaps.saturating_sub(1);
                }
                Some(l) => r.gaps += head.seq - l - 1,
                None => r.gaps += head.seq,
            }
            last_seq = Some(last_seq.map_or(head.seq, |l| l.max(head.seq)));
            let hop_ns = t.saturating_sub(head.send_ns);
            if let Some(tx) = tx.as_mut() {
                let mut slots = head.slots;
                slots[2 * hop_in] = ns32(hop_ns);
                let len_out = c.sizes[c.stage];
                let stage_slot = 2 * c.stage - 1;
                let sent = tx.send(len_out, head.seq as u8, &mut || {
                    let now = monotonic_ns();
                    slots[stage_slot] = ns32(now.saturating_sub(t));
                    Header {
                        seq: head.seq,
                        origin_ns: head.origin_ns,
                        send_ns: now,
                        slots,
                    }
                    .write()
                });
                match sent {
                    Ok(true) => r.sent += 1,
                    Ok(false) => r.send_drops += 1,
                    Err(e) => err = Some(e),
                }
            } else if let Some(h) = h.as_mut()
                && head.seq >= c.warmup
            {
                h.end_to_end.record(t.saturating_sub(head.origin_ns));
                h.hops[hop_in].record(hop_ns);
                let mut known = hop_ns;
                for j in 0..hop_in {
                    h.hops[j].record(head.slots[2 * j] as u64);
                    known += head.slots[2 * j] as u64;
                }
                for k in 1..=hop_in {
                    h.work[k].record(head.slots[2 * k - 1] as u64);
                    known += head.slots[2 * k - 1] as u64;
                }
                // The source's share: what the slots do not account for.
                h.work[0].record(t.saturating_sub(head.origin_ns).saturating_sub(known));
            }
        };
        let got = rx.recv(link::POLL_SLICE, &mut on)?;
        if let Some(e) = err.take() {
            return Err(e);
        }
        let now = monotonic_ns();
        if got {
            last_seen = now;
            // Once samples flow, a silence of many periods means the source is done and its
            // end markers were lost.
            idle_limit = Duration::from_nanos((period_ns * 500.0).max(1e9) as u64);
        } else if now - last_seen > idle_limit.as_nanos() as u64 {
            break;
        }
    }
    if let Some(tx) = tx {
        end_markers(tx.as_mut(), c.sizes[c.stage], end_count.unwrap_or(END))?;
    }
    // Samples never seen at the end (the last ones lost) are gaps too: as many as the source
    // says it sent, or (its markers lost) as many as it was to send, unless stopped early.
    let seen_to = last_seq.map_or(0, |l| l + 1);
    let expected = match end_count {
        Some(n) => Some(n),
        None if !stopped() => Some(c.samples),
        None => None,
    };
    if let Some(n) = expected {
        r.gaps += n.saturating_sub(seen_to);
    }
    if let Some(h) = h {
        r.end_to_end = Some(Distribution::of(&h.end_to_end));
        r.hops = h.hops.iter().map(Distribution::of).collect();
        r.work = h.work.iter().map(Distribution::of).collect();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_round_trips() {
        let h = Header {
            seq: 7,
            origin_ns: 1_234_567_890_123,
            send_ns: 1_234_567_890_999,
            slots: [1, 2, 3, 4, u32::MAX],
        };
        let b = h.write();
        let back = Header::read(&b).expect("a header");
        assert_eq!(
            (back.seq, back.origin_ns, back.send_ns, back.slots),
            (h.seq, h.origin_ns, h.send_ns, h.slots)
        );
        assert!(Header::read(&b[..HEAD - 1]).is_none());
    }

    #[test]
    fn a_body_is_checked_against_its_sample() {
        let mut b = vec![0u8; 4096];
        for (i, x) in b.iter_mut().enumerate().skip(HEAD) {
            *x = link::pattern(9, i);
        }
        assert!(body_intact(&b, 9));
        assert!(!body_intact(&b, 10), "another sample's pattern");
        b[4095] ^= 1;
        assert!(!body_intact(&b, 9), "a changed last byte");
    }

    #[test]
    fn configurations_that_cannot_run_are_refused() {
        let ok = HopConfig {
            transport: Transport::Udp,
            stage: 0,
            stages: 2,
            sizes: vec![64],
            rate_hz: 1000.0,
            samples: 10,
            warmup: 0,
            spin_us: 0,
            prefix: "x".into(),
            dir: PathBuf::from("/tmp"),
            downstream: None,
        };
        assert!(validate(&ok).is_ok());
        let too_big = HopConfig {
            sizes: vec![link::UDP_MAX_PAYLOAD + 1],
            ..ok.clone()
        };
        assert!(validate(&too_big).unwrap_err().contains("at most 65507"));
        let small = HopConfig {
            sizes: vec![HEAD - 1],
            ..ok.clone()
        };
        assert!(validate(&small).unwrap_err().contains("at least"));
        let hops = HopConfig {
            stages: 4,
            ..ok.clone()
        };
        assert!(
            validate(&hops)
                .unwrap_err()
                .contains("1 payload sizes for 3 hops")
        );
        let rate = HopConfig { rate_hz: 0.0, ..ok };
        assert!(validate(&rate).is_err());
    }
}
