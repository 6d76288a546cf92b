//! Benchmark: N viewers at once, each running its own episode over the WebSocket; how
//! fast frames reach them against real time, and the server's sim-to-socket latency.
//!
//! `cargo run --release -p astrodog-server --example viewers -- [VIEWERS] [SPEED]
//! [SCENARIO] [POLICY]` (defaults 20, 1, cat_righting, script/cat_righting), from the
//! repository root; POLICY may be a trained one (`policy/pitch`), loaded as
//! `astrodog serve` loads it (astrodog-train's `PolicyController`). The server runs in
//! this process on a loopback port; the viewers read every frame and parse it as JSON,
//! as a page would.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use astrodog_env::Controller;
use astrodog_server::{PolicyLoader, Server, ServerConfig};
use astrodog_sim::{InitialState, Robot, Scenario};
use astrodog_train::PolicyController;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

/// Trained policies as `astrodog serve` loads them.
struct TrainedPolicies {
    robot: Robot,
}

impl PolicyLoader for TrainedPolicies {
    fn check(&self, path: &Path) -> Result<(), String> {
        PolicyController::check(path, &self.robot).map_err(|e| e.to_string())
    }

    fn load(
        &self,
        path: &Path,
        robot: &Robot,
        scenario: &Scenario,
        _init: &InitialState,
    ) -> Result<Box<dyn Controller>, String> {
        PolicyController::load(path, robot, scenario)
            .map(|c| Box::new(c) as Box<dyn Controller>)
            .map_err(|e| e.to_string())
    }
}

#[derive(Deserialize)]
struct Msg {
    #[serde(rename = "type")]
    ty: String,
    #[serde(default)]
    frame: Option<FrameT>,
    #[serde(default)]
    dropped: Option<u64>,
    /// In `end`: frames the episode produced.
    #[serde(default)]
    frames: Option<u64>,
}

#[derive(Deserialize)]
struct FrameT {
    t: f64,
}

struct Outcome {
    frames: u64,
    expected: u64,
    bytes: u64,
    dropped: u64,
    sim_s: f64,
    wall_s: f64,
}

async fn viewer(addr: SocketAddr, start: String) -> Outcome {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .expect("connect");
    ws.send(Message::text(start)).await.expect("send");
    let (mut frames, mut bytes, mut dropped, mut expected) = (0u64, 0u64, 0u64, 0u64);
    let (mut first, mut last) = (None, None);
    while let Some(Ok(m)) = ws.next().await {
        let Message::Text(text) = m else { continue };
        bytes += text.len() as u64;
        let msg: Msg = serde_json::from_str(text.as_str()).expect("JSON");
        match msg.ty.as_str() {
            "frame" => {
                let t = msg.frame.expect("a frame").t;
                let now = Instant::now();
                first.get_or_insert((now, t));
                last = Some((now, t));
                frames += 1;
            }
            "end" => {
                dropped = msg.dropped.unwrap_or(0);
                expected = msg.frames.unwrap_or(0);
                break;
            }
            "error" => panic!("server error: {text}"),
            _ => {}
        }
    }
    let (f, l) = (first.expect("frames"), last.expect("frames"));
    Outcome {
        frames,
        expected,
        bytes,
        dropped,
        sim_s: l.1 - f.1,
        wall_s: (l.0 - f.0).as_secs_f64(),
    }
}

async fn stats(addr: SocketAddr) -> serde_json::Value {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("GET /api/stats HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = String::new();
    s.read_to_string(&mut buf).await.unwrap();
    serde_json::from_str(buf.split_once("\r\n\r\n").unwrap().1).unwrap()
}

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args.first().map_or(20, |a| a.parse().expect("VIEWERS"));
    let speed: f64 = args.get(1).map_or(1.0, |a| a.parse().expect("SPEED"));
    let scenario = args.get(2).cloned().unwrap_or("cat_righting".into());
    let policy = args.get(3).cloned().unwrap_or("script/cat_righting".into());
    let mut cfg = ServerConfig::in_repo(".", "127.0.0.1:0".parse().unwrap());
    cfg.policy_loader = Arc::new(TrainedPolicies {
        robot: cfg.robot.clone(),
    });
    cfg.limits.max_viewers = cfg.limits.max_viewers.max(n);
    let server = Server::bind(cfg)
        .await
        .expect("server (run from the repository root)");
    let addr = server.local_addr();
    tokio::spawn(server.run(std::future::pending()));
    let start = serde_json::json!({
        "type": "start", "scenario": scenario, "policy": policy, "speed": speed
    })
    .to_string();
    let t0 = Instant::now();
    let tasks: Vec<_> = (0..n)
        .map(|_| tokio::spawn(viewer(addr, start.clone())))
        .collect();
    let mut out = Vec::new();
    for t in tasks {
        out.push(t.await.expect("viewer"));
    }
    let wall = t0.elapsed().as_secs_f64();
    tokio::time::sleep(Duration::from_millis(50)).await;
    let s = stats(addr).await;
    let mut rt: Vec<f64> = out.iter().map(|o| o.sim_s / o.wall_s / speed).collect();
    rt.sort_by(f64::total_cmp);
    let frames: u64 = out.iter().map(|o| o.frames).sum();
    let bytes: u64 = out.iter().map(|o| o.bytes).sum();
    let dropped: u64 = out.iter().map(|o| o.dropped).sum();
    println!("{n} viewers, {scenario} / {policy} at {speed}x, every viewer its own episode");
    println!(
        "  sim time per wall time, relative to {speed}x: min {:.3}  median {:.3}  max {:.3}",
        rt[0],
        rt[rt.len() / 2],
        rt[rt.len() - 1]
    );
    println!(
        "  frames delivered: {frames} in {wall:.2} s = {:.0} frames/s ({:.1} MB/s), dropped {dropped}",
        frames as f64 / wall,
        bytes as f64 / wall / 1e6
    );
    let got = |f: fn(&Outcome) -> u64| out.iter().map(f).collect::<Vec<_>>();
    let per_viewer = got(|o| o.frames);
    println!(
        "  frames per viewer: min {} max {} of {} produced",
        per_viewer.iter().min().unwrap_or(&0),
        per_viewer.iter().max().unwrap_or(&0),
        got(|o| o.expected).iter().max().unwrap_or(&0)
    );
    let l = &s["latency_ms"];
    println!(
        "  sim-to-socket latency over the last {} frames: p50 {} ms  p99 {} ms  max {} ms",
        l["samples"], l["p50"], l["p99"], l["max"]
    );
}
