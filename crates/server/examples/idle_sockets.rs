//! Measurement: N idle sockets (connected, never sending a byte) against the server, then
//! `/api/health` requests while they stay open: how long each takes and what the server
//! did to make room.
//!
//! `cargo run --release -p astrodog-server --example idle_sockets -- [N] [ADDR]`
//! (default 1000), from the repository root. Without ADDR the server runs in this
//! process with the default limits; with ADDR it measures a running `astrodog serve`,
//! for instance one started under a low descriptor limit:
//! `(ulimit -n 256; astrodog serve --addr 127.0.0.1:8090)`, or this example's own server
//! alone, `idle_sockets --serve 127.0.0.1:8090`.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use astrodog_server::{Server, ServerConfig};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// GET over HTTP/1.1 within `limit`: the status code, or None when it took longer.
async fn get(addr: SocketAddr, path: &str, limit: Duration) -> Option<(u16, String)> {
    tokio::time::timeout(limit, async {
        let mut s = TcpStream::connect(addr).await.ok()?;
        let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
        s.write_all(req.as_bytes()).await.ok()?;
        let mut buf = String::new();
        s.read_to_string(&mut buf).await.ok()?;
        let code = buf.split_whitespace().nth(1)?.parse().ok()?;
        Some((code, buf.split_once("\r\n\r\n")?.1.to_string()))
    })
    .await
    .ok()
    .flatten()
}

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--serve") {
        let addr = args.get(1).expect("--serve ADDR").parse().expect("ADDR");
        let server = Server::bind(ServerConfig::in_repo(".", addr))
            .await
            .expect("server (run from the repository root)");
        println!("serving on {}", server.local_addr());
        server.run(std::future::pending()).await.expect("serves");
        return;
    }
    let n: usize = args.first().map_or(1000, |a| a.parse().expect("N"));
    let addr: SocketAddr = match args.get(1) {
        Some(a) => a.parse().expect("ADDR"),
        None => {
            let server = Server::bind(ServerConfig::in_repo(".", "127.0.0.1:0".parse().unwrap()))
                .await
                .expect("server (run from the repository root)");
            let addr = server.local_addr();
            tokio::spawn(server.run(std::future::pending()));
            addr
        }
    };
    let t0 = Instant::now();
    let mut idle = Vec::with_capacity(n);
    for _ in 0..n {
        match tokio::time::timeout(Duration::from_secs(5), TcpStream::connect(addr)).await {
            Ok(Ok(s)) => idle.push(s),
            _ => break,
        }
    }
    println!(
        "{} idle sockets connected to {addr} in {:.2} s",
        idle.len(),
        t0.elapsed().as_secs_f64()
    );
    let mut times = Vec::new();
    let mut failed = 0;
    for _ in 0..20 {
        let t = Instant::now();
        match get(addr, "/api/health", Duration::from_secs(30)).await {
            Some((200, _)) => times.push(t.elapsed().as_secs_f64() * 1e3),
            _ => failed += 1,
        }
    }
    times.sort_by(f64::total_cmp);
    if times.is_empty() {
        println!("/api/health: no answer in 20 tries");
    } else {
        println!(
            "/api/health with them open: {} of 20 answered 200, median {:.1} ms, max {:.1} ms ({failed} failed)",
            times.len(),
            times[times.len() / 2],
            times[times.len() - 1]
        );
    }
    // how many of the idle sockets the server has closed to make room
    let mut closed = 0;
    for s in &mut idle {
        let mut b = [0u8; 1];
        if let Ok(Ok(0)) | Ok(Err(_)) =
            tokio::time::timeout(Duration::from_millis(1), s.read(&mut b)).await
        {
            closed += 1;
        }
    }
    println!(
        "the server closed {closed} of the {} idle sockets",
        idle.len()
    );
    if let Some((_, body)) = get(addr, "/api/stats", Duration::from_secs(30)).await {
        let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
        println!(
            "server: {} connections open, the cap or the descriptor limit met {} times",
            v["connections"], v["connection_cap_hits"]
        );
    }
}
