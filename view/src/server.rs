//! The live server: the Foxglove WebSocket protocol (`foxglove.websocket.v1`) and the built-in
//! page, on one TCP port.
//!
//! Each client has its own thread and a bounded queue. Publishing never waits: a message for a
//! client whose queue is full (a slow viewer, a stalled network) is dropped and counted, so the
//! bus reader — and with it nothing on the hot path — is ever held up by a viewer.
//!
//! Protocol (server side): on connect `serverInfo` then `advertise` with every channel; the
//! client's `subscribe` / `unsubscribe`; each message as a binary frame: opcode 0x01, the
//! subscription id (u32 LE), the log time in ns (u64 LE), the JSON payload.
//!
//! Read-only: no client capability is offered (no `clientPublish`, no services, no parameters)
//! and every other client message is answered with an error status, so a viewer can move no
//! robot. It shows the run to whoever reaches the port: hence loopback by default, and a
//! warning when bound elsewhere (docs/pipeline.md "What each listener trusts").
//!
//! Longer than most files here because of its tests (a third of it): every request the protocol
//! allows, and every abuse a client tried, answered as the protocol says.

use crate::scene::Channel;
use anyhow::{Context, Result};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tungstenite::protocol::{Role, WebSocket};
use tungstenite::{Message, Utf8Bytes};

/// The WebSocket subprotocol Foxglove speaks.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages waiting for one client before new ones are dropped: a few seconds of the view at
/// its rates, more than a viewer that keeps up ever holds.
const QUEUE: usize = 512;
/// How long a client thread waits for the client before it sends what is queued.
const POLL: Duration = Duration::from_millis(20);
/// How long a client may leave what was sent to it unread before it is given up.
const GIVE_UP: Duration = Duration::from_secs(10);
/// How long the server, when it stops, waits for its clients to be told.
const CLOSE_WAIT: Duration = Duration::from_millis(500);
/// Largest HTTP request head accepted.
const MAX_REQUEST: usize = 16 * 1024;

/// The page, self-contained (no CDN, no build step).
const PAGE: &str = include_str!("page.html");

struct Client {
    queue: SyncSender<Vec<u8>>,
    /// Set by the client's thread when it ends.
    closed: Arc<AtomicBool>,
    /// channel index → subscription id.
    subscriptions: Arc<Mutex<HashMap<usize, u32>>>,
}

/// The channel whose latest message the page loads with itself (`/scene.js`), so that it shows
/// the whole picture at once, before its WebSocket has delivered anything.
pub const SNAPSHOT_CHANNEL: usize = super::scene::SCENE;

/// The warning for a server bound beyond this host; None on loopback.
fn exposure_warning(addr: SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "lab: warning: the live view listens on {addr}, not on loopback: anyone who can \
             reach it sees the run (it is read-only and moves no robot); `lab run \
             --live=127.0.0.1:PORT` or `lab view --listen 127.0.0.1:PORT` keeps it on this host"
        )
    })
}

/// A running server.
pub struct Server {
    addr: SocketAddr,
    clients: Arc<Mutex<Vec<Client>>>,
    snapshot: Arc<Mutex<Option<Vec<u8>>>>,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl Server {
    /// Listens on `addr` and serves `channels` (advertised with ids 1, 2, … in this order).
    pub fn start(addr: &str, channels: Vec<Channel>) -> Result<Server> {
        let listener =
            TcpListener::bind(addr).with_context(|| format!("cannot listen on {addr}"))?;
        let addr = listener.local_addr()?;
        if let Some(w) = exposure_warning(addr) {
            eprintln!("{w}");
        }
        let clients: Arc<Mutex<Vec<Client>>> = Arc::default();
        let snapshot: Arc<Mutex<Option<Vec<u8>>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let advertise = Arc::new(advertise(&channels));
        let colours = serde_json::to_string(&crate::palette::ROBOT_COLOURS)?;
        let page = Arc::new(PAGE.replace("/*ROBOT_COLOURS*/[]", &colours));
        let (c, s, shot) = (clients.clone(), stop.clone(), snapshot.clone());
        std::thread::Builder::new()
            .name("view-accept".into())
            .spawn(move || {
                for conn in listener.incoming() {
                    if s.load(Ordering::Relaxed) {
                        break;
                    }
                    let Ok(conn) = conn else { continue };
                    let site = Site {
                        stop: s.clone(),
                        clients: c.clone(),
                        advertise: advertise.clone(),
                        page: page.clone(),
                        snapshot: shot.clone(),
                        channels: channels.len(),
                    };
                    let _ = std::thread::Builder::new()
                        .name("view-client".into())
                        .spawn(move || {
                            if let Err(e) = serve(conn, &site) {
                                bus::say!("lab view: a client: {e:#}");
                            }
                        });
                }
            })?;
        Ok(Server {
            addr,
            clients,
            snapshot,
            dropped: Arc::default(),
            stop,
        })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Connected WebSocket clients.
    pub fn clients(&self) -> usize {
        self.clients
            .lock()
            .map(|c| {
                c.iter()
                    .filter(|c| !c.closed.load(Ordering::Relaxed))
                    .count()
            })
            .unwrap_or(0)
    }

    /// Messages dropped because a client's queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Hands a message of channel `channel` (log time `ns`) to every client subscribed to it;
    /// never blocks.
    pub fn publish(&self, channel: usize, ns: u64, data: &[u8]) {
        if channel == SNAPSHOT_CHANNEL
            && let Ok(mut s) = self.snapshot.lock()
        {
            *s = Some(data.to_vec());
        }
        let Ok(mut clients) = self.clients.lock() else {
            return;
        };
        clients.retain(|c| {
            if c.closed.load(Ordering::Relaxed) {
                return false;
            }
            let Some(sub) = c
                .subscriptions
                .lock()
                .ok()
                .and_then(|s| s.get(&channel).copied())
            else {
                return true;
            };
            match c.queue.try_send(message_data(sub, ns, data)) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            }
        });
    }
}

impl Drop for Server {
    /// Every client is sent a close frame 1001 (going away) by its thread; the server waits a
    /// little for them, so that they see a clean end, not a dropped connection.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Wakes the accept loop so that it sees the flag.
        let _ = TcpStream::connect(self.addr);
        let start = std::time::Instant::now();
        while self.clients() > 0 && start.elapsed() < CLOSE_WAIT {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// The binary "message data" frame.
pub fn message_data(subscription: u32, ns: u64, data: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(13 + data.len());
    m.push(0x01);
    m.extend_from_slice(&subscription.to_le_bytes());
    m.extend_from_slice(&ns.to_le_bytes());
    m.extend_from_slice(data);
    m
}

/// The `advertise` message: channel ids are 1 + the channel's index.
pub fn advertise(channels: &[Channel]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| {
            json!({"id": i + 1, "topic": c.topic, "encoding": "json", "schemaName": c.schema_name,
                   "schema": c.schema.to_string(), "schemaEncoding": "jsonschema"})
        })
        .collect();
    json!({"op": "advertise", "channels": list}).to_string()
}

fn server_info() -> String {
    json!({"op": "serverInfo", "name": "Perimeter lab", "capabilities": [],
           "supportedEncodings": [], "metadata": {}, "sessionId": bus::now_ns().to_string()})
    .to_string()
}

/// The WebSocket accept key for a client's `Sec-WebSocket-Key` (RFC 6455 §4.2.2).
pub fn accept_key(key: &str) -> String {
    let mut h = sha1_smol::Sha1::new();
    h.update(key.trim().as_bytes());
    h.update(b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11");
    base64(&h.digest().bytes())
}

fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// The request line and headers (names lower-cased).
struct Request {
    path: String,
    headers: HashMap<String, String>,
}

fn read_request(r: &mut BufReader<TcpStream>) -> Result<Request> {
    let mut head = Vec::new();
    let mut lines = Vec::new();
    loop {
        let mut line = String::new();
        if r.by_ref().take(MAX_REQUEST as u64).read_line(&mut line)? == 0 {
            anyhow::bail!("connection closed before the request ended");
        }
        head.extend_from_slice(line.as_bytes());
        if head.len() > MAX_REQUEST {
            anyhow::bail!("request head longer than {MAX_REQUEST} bytes");
        }
        let line = line.trim_end().to_string();
        if line.is_empty() {
            break;
        }
        lines.push(line);
    }
    let first = lines.first().context("empty request")?;
    let mut parts = first.split_whitespace();
    let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    if method != "GET" {
        anyhow::bail!("{method} {path}: only GET is served");
    }
    let headers = lines[1..]
        .iter()
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    Ok(Request {
        path: path.to_string(),
        headers,
    })
}

fn respond(s: &mut TcpStream, status: &str, kind: &str, body: &str) -> Result<()> {
    write!(
        s,
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )?;
    Ok(s.flush()?)
}

/// What a connection thread serves.
struct Site {
    stop: Arc<AtomicBool>,
    clients: Arc<Mutex<Vec<Client>>>,
    advertise: Arc<String>,
    page: Arc<String>,
    snapshot: Arc<Mutex<Option<Vec<u8>>>>,
    channels: usize,
}

fn serve(conn: TcpStream, site: &Site) -> Result<()> {
    let Site {
        stop,
        clients,
        advertise,
        page,
        snapshot,
        channels,
    } = site;
    conn.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut reader = BufReader::new(conn.try_clone()?);
    let mut conn = conn;
    let req = read_request(&mut reader)?;
    let upgrade = req
        .headers
        .get("upgrade")
        .is_some_and(|u| u.eq_ignore_ascii_case("websocket"));
    if !upgrade {
        return match req.path.as_str() {
            "/" | "/index.html" => respond(&mut conn, "200 OK", "text/html; charset=utf-8", page),
            "/scene.js" => {
                let latest = snapshot.lock().ok().and_then(|s| s.clone());
                let json = latest
                    .map(|d| String::from_utf8_lossy(&d).into_owned())
                    .unwrap_or_else(|| "null".into());
                let body = format!("const SNAPSHOT = {json};\n");
                respond(&mut conn, "200 OK", "text/javascript; charset=utf-8", &body)
            }
            _ => respond(&mut conn, "404 Not Found", "text/plain", "not found\n"),
        };
    }
    let offered = req
        .headers
        .get("sec-websocket-protocol")
        .is_some_and(|p| p.split(',').any(|p| p.trim() == SUBPROTOCOL));
    let Some(key) = req.headers.get("sec-websocket-key").filter(|_| offered) else {
        return respond(
            &mut conn,
            "400 Bad Request",
            "text/plain",
            &format!("a WebSocket client must offer the {SUBPROTOCOL} subprotocol\n"),
        );
    };
    write!(
        conn,
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {}\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n",
        accept_key(key)
    )?;
    conn.flush()?;
    // A client speaks only after the handshake's answer: nothing of it is left in the reader.
    drop(reader);
    conn.set_read_timeout(Some(POLL))?;
    // Writes wait no longer than reads: a client that does not take what it is sent holds up
    // only its own thread, which keeps reading, and is given up after GIVE_UP.
    conn.set_write_timeout(Some(POLL))?;
    let peer = conn
        .peer_addr()
        .map_or_else(|_| "?".into(), |a| a.to_string());
    let mut ws = WebSocket::from_raw_socket(conn, Role::Server, None);
    ws.send(Message::text(server_info()))?;
    ws.send(Message::text(advertise.as_str()))?;
    let (queue, rx) = sync_channel(QUEUE);
    let subscriptions: Arc<Mutex<HashMap<usize, u32>>> = Arc::default();
    let closed = Arc::new(AtomicBool::new(false));
    clients
        .lock()
        .map_err(|_| anyhow::anyhow!("client list poisoned"))?
        .push(Client {
            queue,
            closed: closed.clone(),
            subscriptions: subscriptions.clone(),
        });
    let result = run_client(&mut ws, &rx, &subscriptions, *channels, stop);
    closed.store(true, Ordering::Relaxed);
    result.with_context(|| format!("client {peer}"))
}

fn would_block(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(e) if matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    ))
}

/// Hands `m` to the WebSocket; false when the socket would not take all of it now (the message
/// stays in the WebSocket's buffer and goes out with a later flush). A full socket is a slow
/// client, not a broken one: it loses queued messages, not its connection (a client whose
/// connection was dropped here mid-burst, under load, is what the slow-client test caught).
fn queue(ws: &mut WebSocket<TcpStream>, m: Message) -> Result<bool> {
    match ws.write(m) {
        Ok(()) => Ok(true),
        Err(e) if would_block(&e) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

fn run_client(
    ws: &mut WebSocket<TcpStream>,
    rx: &Receiver<Vec<u8>>,
    subscriptions: &Mutex<HashMap<usize, u32>>,
    channels: usize,
    stop: &AtomicBool,
) -> Result<()> {
    // When everything handed to the socket last went out: a client that leaves it unread for
    // GIVE_UP is given up. Nothing new is taken from the queue while something is unsent, so
    // what waits for a slow client is bounded by the queue (which drops, counted).
    let mut sent_all = std::time::Instant::now();
    let mut unsent = false;
    loop {
        if stop.load(Ordering::Relaxed) {
            let close = tungstenite::protocol::CloseFrame {
                code: tungstenite::protocol::frame::coding::CloseCode::Away,
                reason: "the run ended".into(),
            };
            let _ = ws.close(Some(close));
            let _ = ws.flush();
            return Ok(());
        }
        match ws.read() {
            Ok(Message::Text(t)) => {
                for answer in handle(&t, subscriptions, channels) {
                    queue(ws, Message::text(answer))?;
                }
            }
            Ok(Message::Binary(b)) => {
                queue(ws, Message::text(binary_status(&b)))?;
            }
            Ok(Message::Close(_)) => return Ok(()),
            Ok(_) => {}
            Err(e) if would_block(&e) => {}
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                return Ok(());
            }
            Err(e) => return Err(e.into()),
        }
        if !unsent {
            for m in rx.try_iter() {
                if !queue(ws, Message::Binary(m.into()))? {
                    // The socket is full: the rest waits in the queue (which drops, counted),
                    // and the flush below says what is unsent.
                    break;
                }
            }
        }
        match ws.flush() {
            Ok(()) => {
                unsent = false;
                sent_all = std::time::Instant::now();
            }
            Err(e) if would_block(&e) => {
                unsent = true;
                if sent_all.elapsed() > GIVE_UP {
                    anyhow::bail!(
                        "it has left what it was sent unread for {} s: given up",
                        GIVE_UP.as_secs()
                    );
                }
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// The status answering a client's binary message: this server takes none (client publishing
/// and service calls, opcodes 0x01 and 0x02, are capabilities it does not offer).
fn binary_status(b: &[u8]) -> String {
    let m = match b.first() {
        None => "an empty binary message".to_string(),
        Some(0x01) => {
            "binary opcode 0x01 (client message data): client publishing is not offered".into()
        }
        Some(0x02) => "binary opcode 0x02 (service call request): services are not offered".into(),
        Some(op) => format!("unknown binary opcode 0x{op:02x}"),
    };
    status(2, m)
}

fn status(level: u8, message: String) -> String {
    json!({"op": "status", "level": level, "message": message}).to_string()
}

/// A client's text message: updates the subscriptions; the status messages answering what
/// cannot be honoured (the protocol's `status` op, level 2 = error, 1 = warning). Each
/// subscription of a `subscribe` is taken or refused on its own, as Foxglove's own servers do.
fn handle(
    text: &Utf8Bytes,
    subscriptions: &Mutex<HashMap<usize, u32>>,
    channels: usize,
) -> Vec<String> {
    let error = |m: String| vec![status(2, m)];
    let Ok(v) = serde_json::from_str::<Value>(text.as_str()) else {
        return error("not a JSON message".into());
    };
    let Ok(mut subs) = subscriptions.lock() else {
        return Vec::new();
    };
    match v["op"].as_str() {
        Some("subscribe") => {
            let Some(list) = v["subscriptions"].as_array() else {
                return error(format!(
                    "subscribe: expected `subscriptions`, an array, got {}",
                    v["subscriptions"]
                ));
            };
            let mut out = Vec::new();
            for s in list {
                let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                    out.push(status(
                        2,
                        format!("subscribe: expected numeric id and channelId, got {s}"),
                    ));
                    continue;
                };
                let Ok(id) = u32::try_from(id) else {
                    out.push(status(
                        2,
                        format!("subscribe: subscription id {id} is out of range (0 to 2^32 - 1)"),
                    ));
                    continue;
                };
                let index = (ch as usize).wrapping_sub(1);
                if index >= channels {
                    out.push(status(2, format!("subscribe: no channel {ch}")));
                } else if subs.values().any(|i| *i == id) {
                    out.push(status(
                        2,
                        format!("subscribe: subscription id {id} is already in use"),
                    ));
                } else if let Some(old) = subs.get(&index) {
                    out.push(status(
                        2,
                        format!(
                            "subscribe: channel {ch} is already subscribed as {old}; unsubscribe it first"
                        ),
                    ));
                } else {
                    subs.insert(index, id);
                }
            }
            out
        }
        Some("unsubscribe") => {
            let Some(list) = v["subscriptionIds"].as_array() else {
                return error(format!(
                    "unsubscribe: expected `subscriptionIds`, an array, got {}",
                    v["subscriptionIds"]
                ));
            };
            let mut out = Vec::new();
            for id in list {
                match id.as_u64() {
                    Some(id) if subs.values().any(|s| u64::from(*s) == id) => {
                        subs.retain(|_, s| u64::from(*s) != id);
                    }
                    Some(id) => out.push(status(
                        1,
                        format!("unsubscribe: no subscription {id}; ignored"),
                    )),
                    None => out.push(status(
                        2,
                        format!("unsubscribe: expected numeric subscription ids, got {id}"),
                    )),
                }
            }
            out
        }
        other => error(format!("operation {other:?} is not supported")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_viewer_cannot_publish_and_an_exposed_server_is_warned_about() {
        let subs = Mutex::new(HashMap::new());
        for op in ["clientAdvertise", "publish", "callService", "setParameters"] {
            let text = Utf8Bytes::from(json!({"op": op, "channels": []}).to_string());
            let answer = handle(&text, &subs, 3);
            assert!(answer[0].contains("is not supported"), "{op}: {answer:?}");
        }
        assert!(server_info().contains(r#""capabilities":[]"#));
        for quiet in ["127.0.0.1:8765", "[::1]:8765"] {
            assert_eq!(exposure_warning(quiet.parse().unwrap()), None);
        }
        let w = exposure_warning("0.0.0.0:8765".parse().unwrap()).unwrap();
        assert!(
            w.contains("listens on 0.0.0.0:8765, not on loopback"),
            "{w}"
        );
    }

    #[test]
    fn the_accept_key_is_rfc_6455s_example() {
        assert_eq!(
            accept_key("dGhlIHNhbXBsZSBub25jZQ=="),
            "s3pPLMBiTxaQ9kYGzzhZRbK+xOo="
        );
        assert_eq!(base64(b"ab"), "YWI=");
        assert_eq!(base64(b"a"), "YQ==");
    }

    #[test]
    fn message_data_is_opcode_subscription_time_payload() {
        let m = message_data(7, 0x0102_0304_0506_0708, b"{}");
        assert_eq!(m, [1, 7, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, b'{', b'}']);
    }

    #[test]
    fn subscriptions_follow_the_clients_requests() {
        let subs = Mutex::new(HashMap::new());
        let t = |s: &str| Utf8Bytes::from(s.to_string());
        let ask = |s: &str| handle(&t(s), &subs, 3);
        assert!(
            ask(r#"{"op":"subscribe","subscriptions":[{"id":4,"channelId":1},{"id":5,"channelId":3}]}"#)
                .is_empty()
        );
        assert_eq!(*subs.lock().unwrap(), HashMap::from([(0, 4), (2, 5)]));
        assert!(ask(r#"{"op":"unsubscribe","subscriptionIds":[4]}"#).is_empty());
        assert_eq!(*subs.lock().unwrap(), HashMap::from([(2, 5)]));
        // Every bad request gets its status, level 2 unless it is harmless; nothing changes.
        let errors = [
            (
                r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":9}]}"#,
                "no channel 9",
            ),
            (
                r#"{"op":"subscribe"}"#,
                "expected `subscriptions`, an array",
            ),
            (r#"{"op":"subscribe","subscriptions":{"id":1}}"#, "an array"),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":"1","channelId":1}]}"#,
                "numeric",
            ),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":4294967301,"channelId":1}]}"#,
                "out of range",
            ),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":5,"channelId":1}]}"#,
                "id 5 is already in use",
            ),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":6,"channelId":3}]}"#,
                "already subscribed as 5",
            ),
            (r#"{"op":"unsubscribe","subscriptionIds":["x"]}"#, "numeric"),
            (r#"{"op":"unsubscribe"}"#, "an array"),
            ("nonsense", "not a JSON"),
        ];
        for (ask_for, says) in errors {
            let answer = ask(ask_for);
            assert!(
                answer.len() == 1 && answer[0].contains(says) && answer[0].contains(r#""level":2"#),
                "{ask_for}: {answer:?}"
            );
        }
        assert_eq!(*subs.lock().unwrap(), HashMap::from([(2, 5)]));
        let warned = ask(r#"{"op":"unsubscribe","subscriptionIds":[77]}"#);
        assert!(warned[0].contains(r#""level":1"#), "{warned:?}");
        // One good and one bad subscription: the good one is taken.
        let mixed = ask(
            r#"{"op":"subscribe","subscriptions":[{"id":8,"channelId":2},{"id":9,"channelId":7}]}"#,
        );
        assert_eq!(mixed.len(), 1);
        assert_eq!(*subs.lock().unwrap(), HashMap::from([(2, 5), (1, 8)]));
        // Binary messages: none is taken.
        for (b, says) in [
            (&b""[..], "empty"),
            (&[1u8, 0, 0][..], "client publishing is not offered"),
            (&[2u8][..], "services are not offered"),
            (&[0x7fu8][..], "unknown binary opcode 0x7f"),
        ] {
            let answer = binary_status(b);
            assert!(
                answer.contains(says) && answer.contains(r#""level":2"#),
                "{answer}"
            );
        }
    }

    /// A server that stops tells its clients: a close frame with code 1001 (going away).
    #[test]
    fn clients_are_told_when_the_run_ends() {
        let server = Server::start("127.0.0.1:0", Vec::new()).unwrap();
        let mut s = TcpStream::connect(server.addr()).unwrap();
        write!(
            s,
            "GET / HTTP/1.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
        )
        .unwrap();
        let mut byte = [0u8; 1];
        let mut head = Vec::new();
        while !head.ends_with(b"\r\n\r\n") {
            s.read_exact(&mut byte).unwrap();
            head.push(byte[0]);
        }
        while server.clients() == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        drop(server);
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        // Frames as they come (the server's are unmasked): serverInfo, advertise, then close.
        loop {
            let mut h = [0u8; 2];
            s.read_exact(&mut h).unwrap();
            let len = match h[1] & 0x7f {
                126 => {
                    let mut l = [0u8; 2];
                    s.read_exact(&mut l).unwrap();
                    u64::from(u16::from_be_bytes(l))
                }
                127 => {
                    let mut l = [0u8; 8];
                    s.read_exact(&mut l).unwrap();
                    u64::from_be_bytes(l)
                }
                n => u64::from(n),
            };
            let mut payload = vec![0u8; len as usize];
            s.read_exact(&mut payload).unwrap();
            if h[0] & 0x0f == 0x8 {
                assert_eq!(u16::from_be_bytes([payload[0], payload[1]]), 1001);
                assert_eq!(&payload[2..], b"the run ended");
                break;
            }
        }
    }

    /// A client that subscribes and then reads nothing: publishing goes on without waiting,
    /// and what its queue cannot hold is dropped and counted.
    #[test]
    fn a_client_that_stops_reading_loses_messages_and_holds_up_nothing() {
        let channel = Channel {
            topic: "/big".into(),
            schema_name: "big".into(),
            schema: json!({"type": "object"}),
        };
        let server = Server::start("127.0.0.1:0", vec![channel]).unwrap();
        let mut s = TcpStream::connect(server.addr()).unwrap();
        write!(
            s,
            "GET / HTTP/1.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
        )
        .unwrap();
        // The answer first: a client speaks only after it (what came with the request would
        // be lost with the request reader's buffer).
        let mut head = Vec::new();
        let mut byte = [0u8; 1];
        while !head.ends_with(b"\r\n\r\n") {
            s.read_exact(&mut byte).unwrap();
            head.push(byte[0]);
        }
        assert!(head.starts_with(b"HTTP/1.1 101"));
        // A masked text frame, as clients send: subscribe to channel 1.
        let text = br#"{"op":"subscribe","subscriptions":[{"id":9,"channelId":1}]}"#;
        let mut frame = vec![0x81, 0x80 | text.len() as u8, 1, 2, 3, 4];
        frame.extend(
            text.iter()
                .enumerate()
                .map(|(i, b)| b ^ [1, 2, 3, 4][i % 4]),
        );
        s.write_all(&frame).unwrap();
        // Publishing until the first drop: the subscription is in once messages are queued.
        let payload = vec![b' '; 64 * 1024];
        let mut sent = 0u64;
        let joined = std::time::Instant::now();
        while server.clients() == 0 {
            assert!(joined.elapsed() < Duration::from_secs(10), "never joined");
            std::thread::sleep(Duration::from_millis(1));
        }
        while server.dropped() == 0 {
            server.publish(0, sent, &payload);
            sent += 1;
            assert!(sent < 1_000_000, "never dropped: the queue is not bounded");
            // A slow client loses messages, not its connection.
            assert_eq!(server.clients(), 1, "the slow client was dropped");
        }
        // 64 KiB messages: the socket buffers take some, the queue QUEUE more, then drops;
        // the client's thread, stuck writing to a full socket, frees hardly a slot.
        for _ in 0..100 {
            server.publish(0, sent, &payload);
        }
        assert!(server.dropped() >= 50, "{}", server.dropped());
        assert_eq!(server.clients(), 1, "the slow client is still served");
    }
}
