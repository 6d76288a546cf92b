//! `astrodog serve` as a person starts it: it prints the address to open, binds
//! loopback, answers on it, refuses bad options in one line, and stops on Ctrl-C.
//! (The server's API and WebSocket are tested in crates/server/tests.)

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::repo;

fn serve(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_astrodog"))
        .arg("serve")
        .args(args)
        .current_dir(repo(""))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs")
}

/// The URL the server prints on its first line of stdout.
fn printed_url(child: &mut Child) -> String {
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    url.to_string()
}

fn get(host_port: &str, path: &str) -> String {
    let mut s = TcpStream::connect(host_port).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {host_port}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

#[test]
fn serve_prints_a_loopback_address_that_answers_and_stops_on_ctrl_c() {
    let mut child = serve(&["--addr", "127.0.0.1:0"]);
    let url = printed_url(&mut child);
    let host_port = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    assert!(host_port.starts_with("127.0.0.1:"), "{url}");
    let health = get(&host_port, "/api/health");
    assert!(health.starts_with("HTTP/1.1 200"), "{health}");
    assert!(health.contains("\"status\":\"ok\""), "{health}");
    assert!(get(&host_port, "/").contains("astrodog"));
    // Ctrl-C
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "serve did not stop on Ctrl-C"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
}

#[test]
fn serve_binds_loopback_by_default() {
    let out = Command::new(env!("CARGO_BIN_EXE_astrodog"))
        .args(["serve", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(help.contains("[default: 127.0.0.1:8080]"), "{help}");
}

#[test]
fn serve_refuses_bad_options_in_one_line() {
    for (args, needle) in [
        (
            &["--addr", "127.0.0.1:0", "--web", "no/such/dir"][..],
            "index.html",
        ),
        (
            &["--addr", "127.0.0.1:0", "--scenarios", "no/such/dir"][..],
            "no scenario",
        ),
        (
            &["--addr", "127.0.0.1:0", "--trajectories", "no/such/dir"][..],
            "trajectories folder no/such/dir: no such folder",
        ),
        (
            &["--addr", "127.0.0.1:0", "--trajectories", "README.md"][..],
            "trajectories folder README.md: not a folder",
        ),
    ] {
        let out = serve(args).wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(needle),
            "{args:?}: {err}"
        );
    }
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = serve(&["--addr", &addr]).wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("cannot listen on") && err.trim_end().lines().count() == 1,
        "{err}"
    );
}

#[test]
fn serve_lists_trained_policy_files_and_says_which_cannot_load() {
    let dir = std::env::temp_dir().join(format!("astrodog-serve-policies-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("broken.safetensors"), b"not a policy").unwrap();
    // a well-formed safetensors file with no tensors: listed, refused with its reason
    // (the listing loads each policy and checks it against the robot)
    let header = br#"{"__metadata__":{}}"#;
    let mut st = (header.len() as u64).to_le_bytes().to_vec();
    st.extend_from_slice(header);
    std::fs::write(dir.join("empty.safetensors"), st).unwrap();
    std::fs::copy(
        common::repo("policies/pitch.safetensors"),
        dir.join("pitch.safetensors"),
    )
    .unwrap();
    let mut child = serve(&["--addr", "127.0.0.1:0", "--policies", dir.to_str().unwrap()]);
    let url = printed_url(&mut child);
    let host_port = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    let resp = get(&host_port, "/api/policies");
    child.kill().unwrap();
    child.wait().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let body = resp.split_once("\r\n\r\n").unwrap().1;
    let list: serde_json::Value = serde_json::from_str(body).unwrap();
    let find = |id: &str| {
        list.as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == id)
            .unwrap_or_else(|| panic!("{id} not in {list}"))
            .clone()
    };
    let broken = find("policy/broken");
    assert_eq!(broken["available"], false);
    assert!(
        broken["reason"].as_str().unwrap().contains("safetensors"),
        "{broken}"
    );
    let empty = find("policy/empty");
    assert_eq!(empty["available"], false);
    assert!(
        empty["reason"]
            .as_str()
            .unwrap()
            .contains("empty.safetensors"),
        "{empty}"
    );
    assert_eq!(find("policy/pitch")["available"], true, "{list}");
    assert_eq!(find("zero")["available"], true);
}
