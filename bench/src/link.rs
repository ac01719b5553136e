//! One hop of the chain over each transport: a sending and a receiving half.
//!
//! Every transport does the same work per sample: the sender fills the whole payload (a
//! pattern that changes with every sample, as a camera or a driver writes its data), stamps
//! the header last and sends; the receiver gets the sample and notes the time. Where the bytes
//! go differs: iceoryx2 loans a sample in shared memory and the filling writes there (the
//! receiver reads it in place, zero copy); a socket copies the filled buffer into the kernel
//! and out again.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::{ErrorKind, Read, Write};
use std::net::UdpSocket;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::Duration;
use twip_rt::clock::monotonic_ns;

/// Bytes at the front of every payload that carry the sample's timing (see `hop`).
pub const HEAD: usize = 48;

/// The largest UDP payload over IPv4 (65 535 − 8 UDP − 20 IP header bytes).
pub const UDP_MAX_PAYLOAD: usize = 65_507;

/// How long one wait blocks before the caller looks at its stop flag and end conditions.
pub const POLL_SLICE: Duration = Duration::from_millis(50);

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// iceoryx2 publish-subscribe plus an event per sample; the receiver blocks on the event
    /// (twip's own pattern, without twip's harness).
    Iox2Event,
    /// iceoryx2 publish-subscribe; the receiver spins on its subscriber for a budget, then
    /// blocks on the event as `Iox2Event` does.
    Iox2Poll,
    /// A Unix domain stream socket, blocking reads.
    Unix,
    /// UDP on the loopback interface, blocking reads.
    Udp,
}

impl Transport {
    pub const ALL: [Transport; 4] = [
        Transport::Iox2Event,
        Transport::Iox2Poll,
        Transport::Unix,
        Transport::Udp,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Transport::Iox2Event => "iox2-event",
            Transport::Iox2Poll => "iox2-poll",
            Transport::Unix => "unix",
            Transport::Udp => "udp",
        }
    }

    pub fn parse(s: &str) -> Result<Transport, String> {
        Transport::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown transport `{s}`: one of {}, or all",
                    Transport::ALL.map(Transport::name).join(", ")
                )
            })
    }

    /// The largest payload the transport can carry in one sample, if it is bounded.
    pub fn max_payload(self) -> Option<usize> {
        match self {
            Transport::Udp => Some(UDP_MAX_PAYLOAD),
            _ => None,
        }
    }

    /// How it can lose a sample, for the report (losses are counted from `seq` either way).
    pub fn loss_mechanism(self) -> &'static str {
        match self {
            Transport::Iox2Event | Transport::Iox2Poll => {
                "a full subscriber buffer overwrites its oldest sample"
            }
            Transport::Unix => "none: a full socket blocks the sender (back-pressure)",
            Transport::Udp => "a full receive buffer drops the datagram",
        }
    }
}

/// Where a receiving half can be reached, passed to the stage that sends to it (which starts
/// after it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Endpoint {
    /// By service name, within the run's iceoryx2 prefix.
    Iox2,
    Unix(PathBuf),
    Udp(u16),
}

/// The byte at `i` of sample `seed`'s body.
#[inline]
pub fn pattern(seed: u8, i: usize) -> u8 {
    (i as u8).wrapping_mul(31).wrapping_add(seed)
}

/// The sending half of a hop.
pub trait Tx {
    /// Sends a `len`-byte payload: the body (bytes from [`HEAD`]) filled with the pattern of
    /// `seed`, then `head` called (it takes the send stamp) for the first [`HEAD`] bytes.
    /// `Ok(false)`: the transport dropped it at the sender.
    fn send(
        &mut self,
        len: usize,
        seed: u8,
        head: &mut dyn FnMut() -> [u8; HEAD],
    ) -> Result<bool, String>;
}

/// The receiving half of a hop.
pub trait Rx {
    /// Waits up to `timeout` for one sample and hands it, with the time it was received, to
    /// `on`. `Ok(false)`: nothing came.
    fn recv(&mut self, timeout: Duration, on: &mut dyn FnMut(&[u8], u64)) -> Result<bool, String>;

    /// Completes the connection once the sender has been started (a stream socket's accept).
    fn accept(&mut self, _timeout: Duration) -> Result<(), String> {
        Ok(())
    }
}

/// A socket's send buffer for one sample: the body's pattern, then the header (stamped last).
fn fill<'b>(
    buf: &'b mut [u8],
    len: usize,
    seed: u8,
    head: &mut dyn FnMut() -> [u8; HEAD],
) -> &'b [u8] {
    let buf = &mut buf[..len];
    for (i, b) in buf.iter_mut().enumerate().skip(HEAD) {
        *b = pattern(seed, i);
    }
    buf[..HEAD].copy_from_slice(&head());
    buf
}

// ---- iceoryx2 ----

fn service_name(hop: usize) -> Result<ServiceName, String> {
    ServiceName::new(&format!("twip-bench/hop{hop}")).map_err(|e| format!("service name: {e:?}"))
}

fn pubsub(
    node: &Node<ipc::Service>,
    hop: usize,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>,
    String,
> {
    node.service_builder(&service_name(hop)?)
        .publish_subscribe::<[u8]>()
        .subscriber_max_buffer_size(twip_interfaces::limits::SUBSCRIBER_BUFFER)
        .history_size(0)
        .open_or_create()
        .map_err(|e| format!("opening the iceoryx2 service of hop {hop}: {e:?}"))
}

fn event(
    node: &Node<ipc::Service>,
    hop: usize,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, String> {
    node.service_builder(&service_name(hop)?)
        .event()
        .open_or_create()
        .map_err(|e| format!("opening the iceoryx2 event of hop {hop}: {e:?}"))
}

pub struct Iox2Tx {
    publisher: Publisher<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
}

impl Iox2Tx {
    pub fn new(node: &Node<ipc::Service>, hop: usize, max_len: usize) -> Result<Self, String> {
        let publisher = pubsub(node, hop)?
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .create()
            .map_err(|e| format!("creating the publisher of hop {hop}: {e:?}"))?;
        let notifier = event(node, hop)?
            .notifier_builder()
            .create()
            .map_err(|e| format!("creating the notifier of hop {hop}: {e:?}"))?;
        Ok(Iox2Tx {
            publisher,
            notifier,
        })
    }
}

impl Tx for Iox2Tx {
    fn send(
        &mut self,
        len: usize,
        seed: u8,
        head: &mut dyn FnMut() -> [u8; HEAD],
    ) -> Result<bool, String> {
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| format!("loaning a {len}-byte sample: {e:?}"))?;
        // The body is written in place, in shared memory: the only copy of the data.
        let mut sample = sample.write_from_fn(|i| if i < HEAD { 0 } else { pattern(seed, i) });
        sample.payload_mut()[..HEAD].copy_from_slice(&head());
        sample
            .send()
            .map_err(|e| format!("sending a sample: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| format!("notifying: {e:?}"))?;
        Ok(true)
    }
}

pub struct Iox2Rx {
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    listener: Listener<ipc::Service>,
    /// The listener's socket, waited on with ppoll: the listener's own timed wait costs five
    /// more syscalls a sample (blocking mode set and reset, the timeout set, a second read).
    fd: i32,
    /// Spin on the subscriber this long before blocking on the event (0: block at once).
    spin_ns: u64,
}

impl Iox2Rx {
    pub fn new(node: &Node<ipc::Service>, hop: usize, spin: Duration) -> Result<Self, String> {
        let subscriber = pubsub(node, hop)?
            .subscriber_builder()
            .buffer_size(twip_interfaces::limits::SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| format!("creating the subscriber of hop {hop}: {e:?}"))?;
        let listener = event(node, hop)?
            .listener_builder()
            .create()
            .map_err(|e| format!("creating the listener of hop {hop}: {e:?}"))?;
        // SAFETY: the descriptor stays the listener's, open as long as it is (we own both).
        let fd = unsafe { listener.file_descriptor().native_handle() };
        Ok(Iox2Rx {
            subscriber,
            listener,
            fd,
            spin_ns: spin.as_nanos() as u64,
        })
    }
}

impl Rx for Iox2Rx {
    fn recv(&mut self, timeout: Duration, on: &mut dyn FnMut(&[u8], u64)) -> Result<bool, String> {
        let start = monotonic_ns();
        let end = start + timeout.as_nanos() as u64;
        let spin_until = start + self.spin_ns;
        loop {
            if let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| format!("receiving: {e:?}"))?
            {
                on(sample.payload(), monotonic_ns());
                return Ok(true);
            }
            let now = monotonic_ns();
            if now >= end {
                return Ok(false);
            }
            if now < spin_until {
                std::hint::spin_loop();
                continue;
            }
            // Sleep until a notification is readable, then consume it (one non-blocking
            // read); a sample published later notifies again. A signal (Ctrl-C, a debugger
            // attaching) returns to the caller's checks.
            let left = end - now;
            let ts = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            let mut pfd = libc::pollfd {
                fd: self.fd,
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one pollfd and a timespec on the stack; no signal mask change.
            let n = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == ErrorKind::Interrupted {
                    return Ok(false);
                }
                return Err(format!("waiting for the event: {e}"));
            }
            match self.listener.try_wait(|_| {}) {
                Ok(_) => {}
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
                    return Ok(false);
                }
                Err(e) => return Err(format!("consuming the event: {e:?}")),
            }
        }
    }
}

// ---- Unix domain stream socket ----

pub struct UnixTx {
    stream: UnixStream,
    buf: Vec<u8>,
}

impl UnixTx {
    pub fn connect(path: &std::path::Path, max_len: usize) -> Result<Self, String> {
        let stream = UnixStream::connect(path)
            .map_err(|e| format!("connecting to {}: {e}", path.display()))?;
        Ok(UnixTx {
            stream,
            buf: vec![0; max_len],
        })
    }
}

impl Tx for UnixTx {
    fn send(
        &mut self,
        len: usize,
        seed: u8,
        head: &mut dyn FnMut() -> [u8; HEAD],
    ) -> Result<bool, String> {
        let buf = fill(&mut self.buf, len, seed, head);
        self.stream
            .write_all(buf)
            .map_err(|e| format!("writing to the Unix socket: {e}"))?;
        Ok(true)
    }
}

pub struct UnixRx {
    listener: UnixListener,
    stream: Option<UnixStream>,
    path: PathBuf,
    len: usize,
    buf: Vec<u8>,
}

impl UnixRx {
    /// Listens at `path` for a sender of `len`-byte samples.
    pub fn bind(path: PathBuf, len: usize) -> Result<Self, String> {
        let _ = std::fs::remove_file(&path);
        let listener =
            UnixListener::bind(&path).map_err(|e| format!("binding {}: {e}", path.display()))?;
        Ok(UnixRx {
            listener,
            stream: None,
            path,
            len,
            buf: vec![0; len],
        })
    }

    pub fn endpoint(&self) -> Endpoint {
        Endpoint::Unix(self.path.clone())
    }
}

impl Drop for UnixRx {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Rx for UnixRx {
    fn accept(&mut self, timeout: Duration) -> Result<(), String> {
        self.listener
            .set_nonblocking(true)
            .map_err(|e| e.to_string())?;
        let until = monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            match self.listener.accept() {
                Ok((stream, _)) => {
                    stream
                        .set_nonblocking(false)
                        .and_then(|()| stream.set_read_timeout(Some(POLL_SLICE)))
                        .map_err(|e| e.to_string())?;
                    self.stream = Some(stream);
                    return Ok(());
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock && monotonic_ns() < until => {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => {
                    return Err(format!(
                        "no sender connected to {} ({e})",
                        self.path.display()
                    ));
                }
            }
        }
    }

    fn recv(&mut self, timeout: Duration, on: &mut dyn FnMut(&[u8], u64)) -> Result<bool, String> {
        let stream = self.stream.as_mut().ok_or("recv before accept")?;
        let end = monotonic_ns() + timeout.as_nanos() as u64;
        let mut got = 0;
        while got < self.len {
            match stream.read(&mut self.buf[got..self.len]) {
                Ok(0) => return Err("the sender closed the Unix socket".into()),
                Ok(n) => got += n,
                // A timeout between samples ends the wait; within one, the rest is coming
                // (unless the stage is stopped or the sender stalls for many waits).
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    if got == 0 && monotonic_ns() >= end {
                        return Ok(false);
                    }
                    if got > 0
                        && (twip_rt::signals::termination_requested()
                            || monotonic_ns() >= end + 10_000_000_000)
                    {
                        return Err(format!(
                            "the Unix socket's sender stopped within a sample ({got} of {} bytes)",
                            self.len
                        ));
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {
                    if got == 0 {
                        return Ok(false);
                    }
                }
                Err(e) => return Err(format!("reading the Unix socket: {e}")),
            }
        }
        on(&self.buf[..self.len], monotonic_ns());
        Ok(true)
    }
}

// ---- UDP on loopback ----

pub struct UdpTx {
    socket: UdpSocket,
    buf: Vec<u8>,
}

impl UdpTx {
    pub fn connect(port: u16, max_len: usize) -> Result<Self, String> {
        let socket = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("binding UDP: {e}"))?;
        socket
            .connect(("127.0.0.1", port))
            .map_err(|e| format!("connecting UDP to port {port}: {e}"))?;
        Ok(UdpTx {
            socket,
            buf: vec![0; max_len],
        })
    }
}

impl Tx for UdpTx {
    fn send(
        &mut self,
        len: usize,
        seed: u8,
        head: &mut dyn FnMut() -> [u8; HEAD],
    ) -> Result<bool, String> {
        let buf = fill(&mut self.buf, len, seed, head);
        match self.socket.send(buf) {
            Ok(n) if n == len => Ok(true),
            Ok(_) => Ok(false),
            Err(e) if matches!(e.raw_os_error(), Some(libc::ENOBUFS | libc::EAGAIN)) => Ok(false),
            // Nobody bound yet (ICMP port unreachable on loopback): a lost datagram too.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(false),
            Err(e) => Err(format!("sending UDP: {e}")),
        }
    }
}

pub struct UdpRx {
    socket: UdpSocket,
    buf: Vec<u8>,
}

impl UdpRx {
    pub fn bind(len: usize) -> Result<Self, String> {
        let socket = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("binding UDP: {e}"))?;
        socket
            .set_read_timeout(Some(POLL_SLICE))
            .map_err(|e| e.to_string())?;
        Ok(UdpRx {
            socket,
            // One byte more than expected: a longer datagram shows as one, not as a fit.
            buf: vec![0; len + 1],
        })
    }

    pub fn endpoint(&self) -> Result<Endpoint, String> {
        Ok(Endpoint::Udp(
            self.socket.local_addr().map_err(|e| e.to_string())?.port(),
        ))
    }
}

impl Rx for UdpRx {
    fn recv(&mut self, timeout: Duration, on: &mut dyn FnMut(&[u8], u64)) -> Result<bool, String> {
        let end = monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            match self.socket.recv(&mut self.buf) {
                Ok(n) => {
                    on(&self.buf[..n], monotonic_ns());
                    return Ok(true);
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    if monotonic_ns() >= end {
                        return Ok(false);
                    }
                }
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => {}
                Err(e) => return Err(format!("receiving UDP: {e}")),
            }
        }
    }
}
