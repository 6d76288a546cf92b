//! What the server refuses from a hostile page or client: foreign Host names (DNS
//! rebinding), idle and slow sockets, links out of the web folder, packages the page does
//! not import; and playback commands for an episode that failed.

mod common;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use astrodog_env::Controller;
use astrodog_server::PolicyLoader;
use astrodog_sim::{InitialState, Robot, Scenario};
use common::{get, start_with, Viewer};
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// GET with a chosen Host header: the status code and body.
async fn get_host(addr: SocketAddr, path: &str, host: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n");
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
    (code, body.to_string())
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("astrodog-hardening-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_naming_another_host_are_refused_api_files_and_socket_alike() {
    let addr = common::start().await;
    let port = addr.port();
    let evil = format!("evil.example:{port}");
    for path in ["/api/health", "/", "/src/main.js", "/ws"] {
        let (code, body) = get_host(addr, path, &evil).await;
        assert_eq!(code, 403, "{path}: {body}");
        assert!(
            body.contains("evil.example") && body.trim_end().lines().count() == 1,
            "{body}"
        );
    }
    // a rebound page: its Origin matches its Host, both foreign
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut().insert("Host", evil.parse().unwrap());
    req.headers_mut()
        .insert("Origin", format!("http://{evil}").parse().unwrap());
    let err = tokio_tungstenite::connect_async(req).await.unwrap_err();
    assert!(err.to_string().contains("403"), "{err}");
    for host in [
        format!("localhost:{port}"),
        format!("127.0.0.1:{port}"),
        format!("[::1]:{port}"),
    ] {
        assert_eq!(get_host(addr, "/api/health", &host).await.0, 200, "{host}");
    }
    assert_eq!(get_host(addr, "/api/health", "localhost").await.0, 403);
    assert_eq!(
        get_host(addr, "/api/health", &format!("localhost:{}", port ^ 1))
            .await
            .0,
        403
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn allow_host_names_more_hosts() {
    let mut cfg = common::config();
    cfg.allowed_hosts = vec!["Dog.Example".into()];
    let addr = start_with(cfg).await;
    let host = format!("dog.example:{}", addr.port());
    assert_eq!(get_host(addr, "/api/health", &host).await.0, 200);
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut().insert("Host", host.parse().unwrap());
    req.headers_mut()
        .insert("Origin", format!("http://{host}").parse().unwrap());
    assert!(tokio_tungstenite::connect_async(req).await.is_ok());
    assert_eq!(get_host(addr, "/api/health", "cat.example").await.0, 403);
}

/// Reads until the server closes the socket; false if it is still open after `secs`.
async fn closed_by_server(s: &mut TcpStream, secs: u64) -> bool {
    let mut buf = [0u8; 1024];
    let end = tokio::time::Instant::now() + Duration::from_secs(secs);
    loop {
        match tokio::time::timeout_at(end, s.read(&mut buf)).await {
            Err(_) => return false,
            Ok(Ok(0)) | Ok(Err(_)) => return true,
            Ok(Ok(_)) => continue,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_and_slow_header_connections_are_closed() {
    let addr =
        common::start_with_limits(|l| l.header_read_timeout = Duration::from_millis(300)).await;
    let mut idle = TcpStream::connect(addr).await.unwrap();
    let mut slow = TcpStream::connect(addr).await.unwrap();
    slow.write_all(b"GET /api/health HTTP/1.1\r\nHost: ")
        .await
        .unwrap();
    assert!(
        closed_by_server(&mut idle, 20).await,
        "a socket that sends nothing"
    );
    assert!(
        closed_by_server(&mut slow, 20).await,
        "headers never finished"
    );
    // a keep-alive connection is closed once idle for as long
    let mut ka = TcpStream::connect(addr).await.unwrap();
    ka.write_all(format!("GET /api/health HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    assert!(
        closed_by_server(&mut ka, 20).await,
        "an idle keep-alive connection"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_sockets_beyond_the_connection_cap_do_not_stop_health() {
    let addr = common::start_with_limits(|l| l.max_connections = 4).await;
    let mut idle = Vec::new();
    for _ in 0..24 {
        idle.push(TcpStream::connect(addr).await.unwrap());
    }
    let (code, _, body) = get(addr, "/api/health").await;
    assert_eq!(code, 200, "{body}");
    let s = common::stats(addr).await;
    assert!(s["connection_cap_hits"].as_u64().unwrap() > 0, "{s}");
    assert!(s["connections"].as_u64().unwrap() <= 4, "{s}");
    // the server closed idle sockets to make room
    let mut closed = 0;
    for s in &mut idle {
        if closed_by_server(s, 1).await {
            closed += 1;
        }
    }
    assert!(closed > 0, "no idle socket was closed");
}

/// A web folder with a link out of it, a link inside it, and packages in node_modules.
fn web_with_links() -> PathBuf {
    let dir = tmp("web");
    let web = dir.join("web");
    let outside = dir.join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("secret.txt"), "SECRET").unwrap();
    std::fs::create_dir_all(web.join("node_modules/three/build")).unwrap();
    std::fs::create_dir_all(web.join("node_modules/evil")).unwrap();
    std::fs::write(web.join("index.html"), "<!doctype html><title>t</title>").unwrap();
    std::fs::write(
        web.join("node_modules/three/build/three.module.js"),
        "export {};",
    )
    .unwrap();
    std::fs::write(web.join("node_modules/evil/index.js"), "EVIL").unwrap();
    std::os::unix::fs::symlink(outside.join("secret.txt"), web.join("leak.txt")).unwrap();
    std::os::unix::fs::symlink(&outside, web.join("out")).unwrap();
    std::os::unix::fs::symlink(web.join("index.html"), web.join("home.html")).unwrap();
    web
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn links_out_of_the_web_folder_and_unimported_packages_are_not_served() {
    let web = web_with_links();
    let mut cfg = common::config();
    cfg.web_dir = web.clone();
    let addr = start_with(cfg).await;
    for path in [
        "/leak.txt",
        "/out/secret.txt",
        "/out/",
        "/node_modules/evil/index.js",
        "/node_modules/",
        "/node_modules/three/../evil/index.js",
        "/node_modules/%2e%2e/leak.txt",
    ] {
        let (code, _, body) = get(addr, path).await;
        assert_eq!(code, 404, "{path}: {body}");
        assert!(
            !body.contains("SECRET") && !body.contains("EVIL"),
            "{path}: {body}"
        );
    }
    for path in [
        "/",
        "/index.html",
        "/home.html",
        "/node_modules/three/build/three.module.js",
    ] {
        let (code, _, body) = get(addr, path).await;
        assert_eq!(code, 200, "{path}: {body}");
    }
    let (_, head, _) = get(addr, "/node_modules/three/build/three.module.js").await;
    assert!(head.to_lowercase().contains("javascript"), "{head}");
    // uplot is not installed there: health says so, with the command that installs it
    let h = common::get_json(addr, "/api/health").await;
    assert_eq!(h["missing_packages"], json!(["uplot"]), "{h}");
    assert!(
        h["install"]
            .as_str()
            .unwrap()
            .starts_with("npm ci --prefix"),
        "{h}"
    );
    std::fs::remove_dir_all(web.parent().unwrap()).unwrap();
}

/// A loader whose files are listed but fail when an episode starts.
struct FailingLoader;

impl PolicyLoader for FailingLoader {
    fn check(&self, _: &Path) -> Result<(), String> {
        Ok(())
    }
    fn load(
        &self,
        _: &Path,
        _: &Robot,
        _: &Scenario,
        _: &InitialState,
    ) -> Result<Box<dyn Controller>, String> {
        Err("this policy fails to load".into())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_an_episode_fails_playback_commands_are_refused() {
    let dir = tmp("failing");
    std::fs::write(dir.join("broken.safetensors"), b"x").unwrap();
    let mut cfg = common::config();
    cfg.policies_dir = dir.clone();
    cfg.policy_loader = Arc::new(FailingLoader);
    let addr = start_with(cfg).await;
    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "pitch", "policy": "policy/broken"}))
        .await;
    let msg = v.expect_error("policy_unavailable").await;
    assert!(msg.contains("fails to load"), "{msg}");
    for cmd in [
        json!({"type": "pause"}),
        json!({"type": "play"}),
        json!({"type": "step", "frames": 1}),
        json!({"type": "speed", "value": 2.0}),
    ] {
        v.send(cmd.clone()).await;
        let m = v.expect_error("no_episode").await;
        assert!(
            m.contains("failed") && m.contains(&ep["episode"].to_string()),
            "{cmd}: {m}"
        );
    }
    v.still_works().await;
    std::fs::remove_dir_all(dir).unwrap();
}
