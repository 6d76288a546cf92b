//! Sim time against wall time, in a test binary of its own so that no other test
//! competes for the two cores while it measures.

mod common;

use std::time::Instant;

use common::{start, Viewer};
use serde_json::{json, Value};

fn t(frame: &Value) -> f64 {
    frame["frame"]["t"].as_f64().unwrap()
}

async fn next_frame(v: &mut Viewer) -> Value {
    loop {
        let m = v.recv().await;
        if m["type"] == "frame" {
            return m;
        }
        assert_eq!(m["type"], "state", "{m}");
    }
}

/// Sim time over wall time between frames received over `secs`, after 0.2 s for a
/// speed change to reach the frames (those already sent went at the old speed; frames
/// arrive in batches of up to 16 ms); every step arrives.
async fn rate(v: &mut Viewer, secs: f64, dt: f64) -> f64 {
    let settle = Instant::now();
    let mut first = next_frame(v).await;
    while settle.elapsed().as_secs_f64() < 0.2 {
        first = next_frame(v).await;
    }
    let t0 = Instant::now();
    let mut last = first.clone();
    while t0.elapsed().as_secs_f64() < secs {
        let m = next_frame(v).await;
        assert_eq!(
            m["seq"],
            last["seq"].as_u64().unwrap() + 1,
            "no step skipped"
        );
        assert!(
            (t(&m) - t(&last) - dt).abs() < 1e-9,
            "one control step apart"
        );
        last = m;
    }
    (t(&last) - t(&first)) / t0.elapsed().as_secs_f64()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_time_advances_at_the_playback_speed() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "cat_righting", "policy": "script/cat_righting"}))
        .await;
    let dt = 1.0 / ep["control_hz"].as_f64().unwrap();
    // pacing never runs ahead of the clock; a loaded machine may fall a little behind
    let r1 = rate(&mut v, 1.0, dt).await;
    assert!((0.8..=1.05).contains(&r1), "real time: {r1}");
    v.send(json!({"type": "speed", "value": 3.0})).await;
    let r3 = rate(&mut v, 1.0, dt).await;
    assert!((2.4..=3.15).contains(&r3), "three times real time: {r3}");
    v.send(json!({"type": "speed", "value": 0.25})).await;
    let r = rate(&mut v, 1.0, dt).await;
    assert!((0.2..=0.27).contains(&r), "a quarter of real time: {r}");
}
