//! A real server on a loopback port, and a small WebSocket and HTTP client for it.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use astrodog_server::{Limits, Server, ServerConfig};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::protocol::CloseFrame;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The repository's configuration on a free loopback port.
pub fn config() -> ServerConfig {
    ServerConfig::in_repo(repo(), "127.0.0.1:0".parse().unwrap())
}

/// Starts a server in the background; returns its address.
pub async fn start_with(cfg: ServerConfig) -> SocketAddr {
    let server = Server::bind(cfg).await.expect("server binds");
    let addr = server.local_addr();
    tokio::spawn(server.run(std::future::pending()));
    addr
}

pub async fn start() -> SocketAddr {
    start_with(config()).await
}

pub async fn start_with_limits(f: impl FnOnce(&mut Limits)) -> SocketAddr {
    let mut cfg = config();
    f(&mut cfg.limits);
    start_with(cfg).await
}

/// GET over plain HTTP/1.1: status line code and body.
pub async fn get(addr: SocketAddr, path: &str) -> (u16, String, String) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut buf))
        .await
        .expect("response in time")
        .unwrap();
    let text = String::from_utf8_lossy(&buf).to_string();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, head.to_string(), body.to_string())
}

pub async fn get_json(addr: SocketAddr, path: &str) -> Value {
    let (code, head, body) = get(addr, path).await;
    assert_eq!(code, 200, "{path}: {head}");
    assert!(
        head.to_lowercase()
            .contains("content-type: application/json"),
        "{head}"
    );
    serde_json::from_str(&body).unwrap_or_else(|e| panic!("{path}: {e}: {body}"))
}

pub async fn stats(addr: SocketAddr) -> Value {
    get_json(addr, "/api/stats").await
}

/// Waits until `/api/stats` satisfies `pred`, for at most `secs`.
pub async fn wait_stats(addr: SocketAddr, secs: f64, pred: impl Fn(&Value) -> bool) -> Value {
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    loop {
        let s = stats(addr).await;
        if pred(&s) {
            return s;
        }
        assert!(
            tokio::time::Instant::now() < end,
            "stats never matched: {s}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// A viewer on the WebSocket.
pub struct Viewer {
    pub ws: Ws,
    /// Frame messages of a `frames` batch not yet returned.
    pending: std::collections::VecDeque<Value>,
}

pub const RECV_TIMEOUT: Duration = Duration::from_secs(20);

impl Viewer {
    /// A viewer over a socket opened by the caller (nothing read yet).
    pub fn from_ws(ws: Ws) -> Self {
        Self {
            ws,
            pending: Default::default(),
        }
    }

    /// Connects and reads the `hello`.
    pub async fn connect(addr: SocketAddr) -> Self {
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .expect("websocket connects");
        let mut v = Self::from_ws(ws);
        let hello = v.recv().await;
        assert_eq!(hello["type"], "hello", "{hello}");
        v
    }

    pub async fn send(&mut self, v: Value) {
        self.send_text(&v.to_string()).await;
    }

    pub async fn send_text(&mut self, s: &str) {
        self.ws.send(Message::text(s)).await.expect("send");
    }

    /// The next JSON message, failing after [`RECV_TIMEOUT`].
    pub async fn recv(&mut self) -> Value {
        self.try_recv(RECV_TIMEOUT)
            .await
            .expect("a message in time")
    }

    /// The next JSON message within `t`, or None; the frame messages of a `frames`
    /// batch one by one, as if each came on its own.
    pub async fn try_recv(&mut self, t: Duration) -> Option<Value> {
        if let Some(m) = self.pending.pop_front() {
            return Some(m);
        }
        let m = self.try_recv_message(t).await?;
        if m["type"] != "frames" {
            return Some(m);
        }
        let batch = m["frames"]
            .as_array()
            .expect("a frames batch holds an array");
        assert!(!batch.is_empty(), "a frames batch is never empty");
        self.pending.extend(batch.iter().cloned());
        self.pending.pop_front()
    }

    /// The next WebSocket message as sent, within `t`, or None.
    pub async fn try_recv_message(&mut self, t: Duration) -> Option<Value> {
        loop {
            let m = match tokio::time::timeout(t, self.ws.next()).await {
                Err(_) => return None,
                Ok(m) => m,
            };
            match m {
                Some(Ok(Message::Text(t))) => {
                    return Some(serde_json::from_str(t.as_str()).expect("server sends JSON"))
                }
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
                Some(Ok(Message::Close(c))) => {
                    return Some(json!({"type": "closed", "code": close_code(c)}))
                }
                Some(Ok(other)) => panic!("unexpected message {other:?}"),
                None => return Some(json!({"type": "closed", "code": null})),
                Some(Err(e)) => return Some(json!({"type": "closed", "error": e.to_string()})),
            }
        }
    }

    /// The next message of type `ty`, skipping frames and others.
    pub async fn recv_type(&mut self, ty: &str) -> Value {
        loop {
            let m = self.recv().await;
            if m["type"] == ty {
                return m;
            }
            assert_ne!(m["type"], "closed", "closed while waiting for {ty}: {m}");
        }
    }

    /// The next `error` message (the error itself, failing on anything but frames).
    pub async fn expect_error(&mut self, code: &str) -> String {
        loop {
            let m = self.recv().await;
            match m["type"].as_str() {
                Some("frame") | Some("state") | Some("end") => continue,
                Some("error") => {
                    assert_eq!(m["code"], code, "{m}");
                    let msg = m["message"].as_str().expect("a message").to_string();
                    assert!(!msg.is_empty());
                    return msg;
                }
                _ => panic!("expected error {code}, got {m}"),
            }
        }
    }

    /// Pings and waits for the pong: the connection still works.
    pub async fn still_works(&mut self) {
        self.send(json!({"type": "ping"})).await;
        loop {
            let m = self.recv().await;
            if m["type"] == "pong" {
                return;
            }
            assert!(
                ["frame", "state", "end", "error"].contains(&m["type"].as_str().unwrap_or("")),
                "{m}"
            );
        }
    }

    /// Starts an episode and returns its `episode` message.
    pub async fn start(&mut self, req: Value) -> Value {
        let mut req = req;
        req["type"] = json!("start");
        self.send(req).await;
        loop {
            let m = self.recv().await;
            match m["type"].as_str() {
                Some("episode") => return m,
                // the end of the previous episode may still be on its way
                Some("frame" | "state" | "end") => continue,
                _ => panic!("expected an episode, got {m}"),
            }
        }
    }
}

fn close_code(c: Option<CloseFrame>) -> Value {
    c.map(|c| json!(u16::from(c.code))).unwrap_or(Value::Null)
}
