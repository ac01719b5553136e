//! The launcher's control plane: `twip swap` and `twip ps` ask the running launcher over an
//! iceoryx2 request-response service in the launch's prefix ([`topics::CONTROL`]), JSON in a
//! fixed-size [`ControlMessage`] both ways. Requests and replies each notify an event service
//! so that both sides sleep until there is something to read.

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use twip_components::plan::SwapConfig;
use twip_components::runtime::open_event;
use twip_interfaces::{ControlMessage, limits, topics};
use twip_rt::resources::iceoryx_config;

/// Event service a reply notifies (the request side is [`topics::CONTROL`]).
const REPLY_EVENT: &str = "twip/launcher/reply";

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "request", rename_all = "snake_case")]
pub enum Request {
    /// Launch and component state.
    Ps,
    /// Replace a running component (see `twip swap --help`).
    Swap(SwapConfig),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Response {
    pub ok: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(default)]
    pub body: serde_json::Value,
}

impl Response {
    pub fn ok(body: serde_json::Value) -> Response {
        Response {
            ok: true,
            error: None,
            body,
        }
    }

    pub fn refused(why: impl Into<String>) -> Response {
        Response {
            ok: false,
            error: Some(why.into()),
            body: serde_json::Value::Null,
        }
    }
}

type Service = ipc::Service;
pub type Pending = ActiveRequest<Service, ControlMessage, (), ControlMessage, ()>;

fn ipc<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> String {
    move |e| format!("{what}: {e:?}")
}

fn service(
    node: &Node<Service>,
) -> Result<
    iceoryx2::service::port_factory::request_response::PortFactory<
        Service,
        ControlMessage,
        (),
        ControlMessage,
        (),
    >,
    String,
> {
    let name = ServiceName::new(topics::CONTROL).map_err(ipc("control service name"))?;
    node.service_builder(&name)
        .request_response::<ControlMessage, ControlMessage>()
        .max_clients(limits::MAX_NODES)
        .max_servers(1)
        .max_nodes(limits::MAX_NODES)
        .max_active_requests_per_client(2)
        .open_or_create()
        .map_err(ipc("opening the launcher's control service"))
}

/// The launcher's side.
pub struct ControlServer {
    server: Server<Service, ControlMessage, (), ControlMessage, ()>,
    pub listener: Listener<Service>,
    reply: Notifier<Service>,
}

impl ControlServer {
    pub fn new(node: &Node<Service>) -> Result<ControlServer, String> {
        let server = service(node)?
            .server_builder()
            .create()
            .map_err(ipc("creating the launcher's control server"))?;
        let listener = open_event(node, topics::CONTROL)
            .map_err(|e| e.to_string())?
            .listener_builder()
            .create()
            .map_err(ipc("listening for control requests"))?;
        let reply = open_event(node, REPLY_EVENT)
            .map_err(|e| e.to_string())?
            .notifier_builder()
            .create()
            .map_err(ipc("creating the reply notifier"))?;
        Ok(ControlServer {
            server,
            listener,
            reply,
        })
    }

    /// The next request, with what it asks or why it could not be read.
    pub fn receive(&self) -> Option<(Pending, Result<Request, String>)> {
        let _ = self.listener.try_wait(|_| {});
        match self.server.receive() {
            Ok(Some(active)) => {
                let req = active
                    .payload()
                    .text()
                    .map_err(|e| format!("a request that is not UTF-8: {e}"))
                    .and_then(|t| {
                        serde_json::from_str::<Request>(t)
                            .map_err(|e| format!("an unreadable request: {e}"))
                    });
                Some((active, req))
            }
            Ok(None) => None,
            Err(e) => {
                tracing::warn!("receiving a control request failed: {e:?}");
                None
            }
        }
    }

    pub fn respond(&self, to: Pending, r: &Response) {
        let text = serde_json::to_string(r).expect("responses serialise");
        let msg = ControlMessage::from_text(&text).unwrap_or_else(|| {
            let short = serde_json::to_string(&Response::refused(
                "the reply does not fit in a control message",
            ))
            .expect("responses serialise");
            ControlMessage::from_text(&short).expect("a short reply fits")
        });
        if let Err(e) = to.send_copy(msg) {
            tracing::warn!("replying to a control request failed: {e:?}");
        }
        drop(to);
        let _ = self.reply.notify();
    }
}

/// Asks the launcher of `prefix`, waiting at most `timeout` for its reply.
pub fn ask(prefix: &str, req: &Request, timeout: Duration) -> Result<Response, String> {
    let cfg = iceoryx_config(prefix).map_err(|e| e.to_string())?;
    let node = NodeBuilder::new()
        .name(&NodeName::new("twip-cli").map_err(ipc("node name"))?)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Service>()
        .map_err(ipc("creating a node in the launch"))?;
    let client: Client<Service, ControlMessage, (), ControlMessage, ()> = service(&node)?
        .client_builder()
        .create()
        .map_err(ipc("creating a control client"))?;
    let listener = open_event(&node, REPLY_EVENT)
        .map_err(|e| e.to_string())?
        .listener_builder()
        .create()
        .map_err(ipc("listening for replies"))?;
    let notifier = open_event(&node, topics::CONTROL)
        .map_err(|e| e.to_string())?
        .notifier_builder()
        .create()
        .map_err(ipc("creating a request notifier"))?;
    let text = serde_json::to_string(req).expect("requests serialise");
    let msg = ControlMessage::from_text(&text)
        .ok_or_else(|| format!("the request is too long ({} bytes)", text.len()))?;
    let pending = client
        .send_copy(msg)
        .map_err(ipc("sending the request (is the launcher running?)"))?;
    notifier.notify().map_err(ipc("notifying the launcher"))?;
    let until = Instant::now() + timeout;
    loop {
        if let Some(r) = pending
            .receive()
            .map_err(ipc("receiving the launcher's reply"))?
        {
            let text = r
                .payload()
                .text()
                .map_err(|e| format!("a reply that is not UTF-8: {e}"))?;
            return serde_json::from_str(text).map_err(|e| format!("an unreadable reply: {e}"));
        }
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(format!(
                "the launcher did not reply within {timeout:?} (is it still running?)"
            ));
        }
        if !pending.is_connected() && pending.number_of_server_connections() == 0 {
            return Err("the launcher is gone".into());
        }
        let _ = listener.timed_wait(|_| {}, left.min(Duration::from_millis(500)));
    }
}
