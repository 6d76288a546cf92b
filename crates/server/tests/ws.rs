//! The WebSocket against a real server on a loopback port: each viewer's episode,
//! frames in order at the scenario's rate of sim time with the contract's fields,
//! playback controls, and a clear error for every bad input.

mod common;

use std::time::{Duration, Instant};

use common::{start, start_with_limits, wait_stats, Viewer};
use serde_json::{json, Value};

const HZ: f64 = 240.0;

fn t(frame: &Value) -> f64 {
    frame["frame"]["t"].as_f64().unwrap()
}

/// Reads frames until `n` have arrived (other message types are returned too).
async fn frames(v: &mut Viewer, n: usize) -> Vec<Value> {
    let mut out = Vec::new();
    while out.len() < n {
        let m = v.recv().await;
        match m["type"].as_str().unwrap() {
            "frame" => out.push(m),
            "state" => {}
            other => panic!("unexpected {other}: {m}"),
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_arrive_in_order_with_the_contract_fields_then_the_summary() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "pitch", "policy": "zero", "speed": 10}))
        .await;
    let id = ep["episode"].as_u64().unwrap();
    assert_eq!(ep["control_hz"], HZ);
    assert_eq!(ep["frames"], 1921);
    assert_eq!(ep["joint_names"].as_array().unwrap().len(), 12);
    assert_eq!(ep["target_quat_wxyz"], json!([1.0, 0.0, 0.0, 0.0]));
    let links = ep["link_names"].as_array().unwrap().len();
    let mut seq = 0u64;
    let end = loop {
        let m = v.recv().await;
        if m["type"] == "end" {
            break m;
        }
        assert_eq!(m["type"], "frame", "{m}");
        assert_eq!(m["episode"], id);
        assert_eq!(
            m["seq"], seq,
            "in order, none lost on a fast loopback reader"
        );
        let f = &m["frame"];
        assert!(
            (t(&m) - seq as f64 / HZ).abs() < 1e-9,
            "t = seq / control_hz"
        );
        for (key, len) in [
            ("base_pos", 3),
            ("quat_wxyz", 4),
            ("euler_deg", 3),
            ("base_angvel", 3),
            ("q", 12),
            ("qd", 12),
            ("tau", 12),
            ("targets", 12),
            ("com", 3),
        ] {
            assert_eq!(f[key].as_array().map(|a| a.len()), Some(len), "{key}");
        }
        assert!(f["self_collisions"].is_array());
        assert!(f["reward"]["total"].is_number());
        assert!(
            f.get("link_poses").is_none(),
            "the page poses the {links} links by kinematics"
        );
        assert_eq!(m["attitude_error_deg"].as_array().map(|a| a.len()), Some(3));
        if seq == 0 {
            let err = m["attitude_error_deg"][1].as_f64().unwrap();
            assert!((err - 140.0).abs() < 1e-3, "the target is level: {err}");
            let pitch = f["euler_deg"][1].as_f64().unwrap();
            assert!(
                (pitch - 140.0).abs() < 1e-3,
                "starts at the scenario's 140 deg: {pitch}"
            );
        }
        seq += 1;
    };
    assert_eq!(seq, 1921);
    assert_eq!(end["episode"], id);
    assert_eq!(end["frames"], 1921);
    assert_eq!(end["dropped"], 0);
    assert_eq!(end["summary"]["steps"], 1920);
    assert_eq!(end["summary"]["controller"], "zero policy");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_holds_the_simulation_and_step_advances_it_frame_by_frame() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "zero_g", "policy": "script/vigorous", "paused": true}))
        .await;
    assert_eq!(ep["paused"], true);
    let f0 = frames(&mut v, 1).await;
    assert_eq!(
        f0[0]["seq"], 0,
        "the first frame shows the start while paused"
    );
    assert!(
        v.try_recv(Duration::from_millis(300)).await.is_none(),
        "paused"
    );
    v.send(json!({"type": "step"})).await;
    assert_eq!(v.recv_type("state").await["paused"], true);
    assert_eq!(frames(&mut v, 1).await[0]["seq"], 1);
    v.send(json!({"type": "step", "frames": 5})).await;
    let f = frames(&mut v, 5).await;
    let seqs: Vec<u64> = f.iter().map(|m| m["seq"].as_u64().unwrap()).collect();
    assert_eq!(seqs, [2, 3, 4, 5, 6]);
    assert!(
        v.try_recv(Duration::from_millis(200)).await.is_none(),
        "held after the steps"
    );
    v.send(json!({"type": "play"})).await;
    assert_eq!(v.recv_type("state").await["paused"], false);
    let f = frames(&mut v, 24).await;
    assert_eq!(f[23]["seq"], 30);
    v.send(json!({"type": "pause"})).await;
    assert_eq!(v.recv_type("state").await["paused"], true);
    // frames already on the way may still arrive, then nothing
    while v.try_recv(Duration::from_millis(300)).await.is_some() {}
    v.still_works().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_runs_the_last_start_again_as_a_new_episode() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    v.send(json!({"type": "restart"})).await;
    v.expect_error("no_episode").await;
    let a = v
        .start(json!({"scenario": "yaw", "initial_attitude_deg": [0, 30, 0], "paused": true}))
        .await;
    frames(&mut v, 1).await;
    v.send(json!({"type": "restart"})).await;
    let b = v.recv_type("episode").await;
    assert_ne!(a["episode"], b["episode"]);
    assert_eq!(
        b["scenario"]["initial"]["attitude_deg"],
        json!([0.0, 30.0, 0.0])
    );
    let f = frames(&mut v, 1).await;
    assert_eq!(
        f[0]["episode"], b["episode"],
        "no frame of the old episode after the new one"
    );
    assert_eq!(f[0]["seq"], 0);
    assert!((f[0]["frame"]["euler_deg"][1].as_f64().unwrap() - 30.0).abs() < 1e-3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_bad_input_gets_a_clear_error_and_the_connection_stays_usable() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    let cases: Vec<(String, &str, &str)> = vec![
        ("{\"type\": \"start\", ".into(), "bad_json", "malformed JSON"),
        ("not json at all".into(), "bad_json", "malformed JSON"),
        (json!({"type": "fly"}).to_string(), "bad_message", "unknown variant"),
        (json!({"type": "start"}).to_string(), "bad_message", "scenario"),
        (json!({"type": "start", "scenario": "pitch", "colour": 1}).to_string(), "bad_message", "colour"),
        (json!({"type": "start", "scenario": "../../etc/passwd"}).to_string(), "unknown_scenario", "known: "),
        (json!({"type": "start", "scenario": "pitch", "policy": "genius"}).to_string(), "unknown_policy", "genius"),
        (json!({"type": "start", "scenario": "pitch", "initial_attitude_deg": [120, 0, 0]}).to_string(), "out_of_range", "roll"),
        (json!({"type": "start", "scenario": "pitch", "target_attitude_deg": [0, 200, 0]}).to_string(), "out_of_range", "target.attitude_deg"),
        (json!({"type": "start", "scenario": "pitch", "initial_attitude_deg": [0, 1e300, 0]}).to_string(), "out_of_range", "within"),
        (json!({"type": "start", "scenario": "airbearing", "initial_attitude_deg": [10, -90, 0]}).to_string(), "out_of_range", "planar"),
        (json!({"type": "start", "scenario": "pitch", "speed": 50}).to_string(), "out_of_range", "speed"),
        (json!({"type": "pause"}).to_string(), "no_episode", "start"),
        (json!({"type": "speed", "value": 0.01}).to_string(), "out_of_range", "speed"),
        (json!({"type": "step", "frames": 0}).to_string(), "out_of_range", "step"),
        (format!("{{\"type\":\"ping\",\"pad\":\"{}\"}}", "x".repeat(8000)), "too_large", "limit"),
    ];
    for (text, code, needle) in cases {
        v.send_text(&text).await;
        let msg = v.expect_error(code).await;
        assert!(
            msg.contains(needle),
            "{text:.60}: {msg:?} does not mention {needle:?}"
        );
        v.still_works().await;
    }
    v.ws.send(tokio_tungstenite::tungstenite::Message::binary(vec![
        1, 2, 3,
    ]))
    .await
    .unwrap();
    assert!(v.expect_error("bad_message").await.contains("binary"));
    v.still_works().await;
    // and a good start still works on the same connection
    v.start(json!({"scenario": "pitch", "speed": 10})).await;
    frames(&mut v, 10).await;
}

use futures_util::SinkExt;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_messages_is_rate_limited_without_wedging_the_server() {
    let addr = start().await;
    let mut flooder = Viewer::connect(addr).await;
    let mut other = Viewer::connect(addr).await;
    other
        .start(json!({"scenario": "cat_righting", "policy": "script/cat_righting", "speed": 2}))
        .await;
    for _ in 0..2000 {
        flooder.send(json!({"type": "ping"})).await;
    }
    let mut pongs = 0;
    let mut limited = 0;
    while let Some(m) = flooder.try_recv(Duration::from_millis(500)).await {
        match m["type"].as_str().unwrap() {
            "pong" => pongs += 1,
            "error" => {
                assert_eq!(m["code"], "rate_limited", "{m}");
                assert!(m["message"].as_str().unwrap().contains("too many messages"));
                limited += 1;
            }
            _ => panic!("{m}"),
        }
    }
    assert!(limited >= 1, "the flood is reported");
    assert!(limited <= 5, "but not once per message: {limited}");
    assert!(pongs < 200, "the excess is ignored: {pongs} pongs");
    // the other viewer's episode went on meanwhile, frames in order
    let f = frames(&mut other, 50).await;
    assert!(f
        .windows(2)
        .all(|w| w[1]["seq"].as_u64() > w[0]["seq"].as_u64()));
    tokio::time::sleep(Duration::from_millis(300)).await;
    flooder.still_works().await;
    assert_eq!(common::get_json(addr, "/api/health").await["status"], "ok");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_message_over_the_protocol_limit_closes_the_connection_with_1009() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    let huge = format!("{{\"type\":\"ping\",\"pad\":\"{}\"}}", "x".repeat(200_000));
    let _ =
        v.ws.send(tokio_tungstenite::tungstenite::Message::text(huge))
            .await;
    let m = v.recv().await;
    assert_eq!(m["type"], "closed", "{m}");
    assert_eq!(m["code"], 1009, "message too big: {m}");
    // the server goes on
    Viewer::connect(addr).await.still_works().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_viewers_each_get_their_own_episode() {
    let addr = start().await;
    let mut tasks = Vec::new();
    for i in 0..20 {
        tasks.push(tokio::spawn(async move {
            let pitch = -95.0 + 10.0 * i as f64;
            let mut v = Viewer::connect(addr).await;
            let ep = v
                .start(json!({
                    "scenario": "pitch",
                    "policy": if i % 2 == 0 { "zero" } else { "script/cat_righting" },
                    "initial_attitude_deg": [0, pitch, 0],
                }))
                .await;
            let f = frames(&mut v, 240).await;
            assert_eq!(f[0]["seq"], 0);
            for (k, m) in f.iter().enumerate() {
                assert_eq!(
                    m["episode"], ep["episode"],
                    "viewer {i} got another's frame"
                );
                if k > 0 {
                    assert!(
                        m["seq"].as_u64() > f[k - 1]["seq"].as_u64(),
                        "viewer {i}: in order"
                    );
                }
            }
            let p0 = f[0]["frame"]["euler_deg"][1].as_f64().unwrap();
            assert!(
                (p0 - pitch).abs() < 1e-3,
                "viewer {i} starts at its own pitch {pitch}: {p0}"
            );
            (ep["episode"].as_u64().unwrap(), v)
        }));
    }
    let mut ids = Vec::new();
    let mut viewers = Vec::new();
    for t in tasks {
        let (id, v) = t.await.unwrap();
        ids.push(id);
        viewers.push(v);
    }
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 20, "one episode per viewer");
    let s = common::stats(addr).await;
    assert_eq!(s["viewers"], 20, "{s}");
    drop(viewers);
    wait_stats(addr, 5.0, |s| {
        s["viewers"] == 0 && s["episodes_running"] == 0
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_closed_tab_frees_its_episode() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    v.start(json!({"scenario": "airbearing", "speed": 0.1}))
        .await;
    frames(&mut v, 2).await;
    assert_eq!(common::stats(addr).await["episodes_running"], 1);
    drop(v);
    wait_stats(addr, 3.0, |s| {
        s["episodes_running"] == 0 && s["viewers"] == 0
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_start_ends_the_viewers_previous_episode() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    v.start(json!({"scenario": "airbearing", "speed": 0.1}))
        .await;
    frames(&mut v, 1).await;
    let b = v.start(json!({"scenario": "pitch", "speed": 0.1})).await;
    let f = frames(&mut v, 1).await;
    assert_eq!(f[0]["episode"], b["episode"]);
    wait_stats(addr, 3.0, |s| s["episodes_running"] == 1).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_viewer_loses_frames_but_stalls_neither_its_simulation_nor_others() {
    // the repository's scenarios and a long one: its frames (9,601) must be more than the
    // loopback's socket buffers hold, so that the slow viewer's queue overflows
    let dir = std::env::temp_dir().join(format!("astrodog-slow-viewer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(common::repo().join("tests/scenarios")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
        }
    }
    let zero_g = std::fs::read_to_string(dir.join("zero_g.toml")).unwrap();
    let long = zero_g
        .replace("name = \"zero_g\"", "name = \"long\"")
        .replace("duration_s = 8.0", "duration_s = 40.0");
    assert_ne!(long, zero_g);
    std::fs::write(dir.join("long.toml"), long).unwrap();
    let mut cfg = common::config();
    cfg.scenarios_dir = dir.clone();
    let addr = common::start_with(cfg).await;
    // a viewer with a tiny receive window that never reads
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    let stream = sock.connect(addr).await.unwrap();
    let (mut slow, _) = tokio_tungstenite::client_async(
        format!("ws://{addr}/ws"),
        tokio_tungstenite::MaybeTlsStream::Plain(stream),
    )
    .await
    .unwrap();
    let start = json!({"type": "start", "scenario": "long", "speed": 10}).to_string();
    slow.send(tokio_tungstenite::tungstenite::Message::text(start))
        .await
        .unwrap();
    // a viewer that keeps up, at the same time
    let mut fast = Viewer::connect(addr).await;
    let t0 = Instant::now();
    fast.start(json!({"scenario": "airbearing", "speed": 10}))
        .await;
    let end = fast.recv_type("end").await;
    assert_eq!(end["dropped"], 0);
    assert_eq!(end["frames"], 2161);
    let secs = t0.elapsed().as_secs_f64();
    // 18 s of sim time at 10x is 1.8 s; the slow viewer must not slow it down
    assert!(secs < 6.0, "the fast viewer took {secs} s");
    // the slow viewer's simulation ran to its end without it reading a byte
    wait_stats(addr, 10.0, |s| s["episodes_running"] == 0).await;
    let s = common::stats(addr).await;
    assert!(s["frames_dropped"].as_u64().unwrap() > 0, "{s}");
    // now it reads: a gap-tolerant, ordered stream and an end that counts the drops
    let mut slow = Viewer::from_ws(slow);
    let mut last = None;
    let end = loop {
        let m = slow.recv().await;
        match m["type"].as_str().unwrap() {
            "frame" => {
                let seq = m["seq"].as_u64().unwrap();
                assert!(last.is_none_or(|l| seq > l), "in order");
                last = Some(seq);
            }
            "end" => break m,
            _ => {}
        }
    };
    assert!(end["dropped"].as_u64().unwrap() > 0, "{end}");
    assert_eq!(last, Some(9600), "the newest frames are kept");
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_over_the_limit_is_told_the_server_is_busy() {
    let addr = start_with_limits(|l| l.max_viewers = 2).await;
    let _a = Viewer::connect(addr).await;
    let _b = Viewer::connect(addr).await;
    let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let mut c = Viewer::from_ws(ws);
    let m = c.recv().await;
    assert_eq!(m["code"], "busy", "{m}");
    assert_eq!(c.recv().await["code"], 1013, "try again later");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_of_other_sites_cannot_open_the_socket() {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let addr = start().await;
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut()
        .insert("Origin", "http://evil.example".parse().unwrap());
    let err = tokio_tungstenite::connect_async(req).await.unwrap_err();
    assert!(err.to_string().contains("403"), "{err}");
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut()
        .insert("Origin", format!("http://{addr}").parse().unwrap());
    assert!(tokio_tungstenite::connect_async(req).await.is_ok());
}
