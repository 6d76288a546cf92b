//! A grounded scenario over the WebSocket: the episode message carries its ground plane,
//! the frames their ground contacts, force and phase, and the end message the touchdown
//! summary, consistent with the frames sent.

mod common;

use common::{get_json, start, Viewer};
use serde_json::{json, Value};

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("an array");
    assert_eq!(a.len(), 3, "{v}");
    [0, 1, 2].map(|k| a[k].as_f64().expect("a number"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_landing_on_a_slope_sends_the_plane_the_contacts_and_the_touchdown() {
    let addr = start().await;
    // the catalog lists the grounded scenarios with their planes, free flight without one
    let scenarios = get_json(addr, "/api/scenarios").await;
    let find = |id: &str| {
        scenarios
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["id"] == id)
            .unwrap_or_else(|| panic!("{id} listed: {scenarios}"))
            .clone()
    };
    let fl = find("flight_landing");
    assert_eq!(vec3(&fl["ground_plane"]["normal"]), [0.0, 0.0, 1.0]);
    assert_eq!(vec3(&fl["ground_plane"]["point"]), [0.0, 0.0, -1.0]);
    assert!(find("pitch").get("ground_plane").is_none());
    let policies = get_json(addr, "/api/policies").await;
    assert!(
        policies
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["id"] == "landing" && p["available"] == true),
        "{policies}"
    );

    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "landing_slope", "policy": "landing", "speed": 10}))
        .await;
    let id = ep["episode"].as_u64().unwrap();
    let plane = &ep["ground_plane"];
    let n = vec3(&plane["normal"]);
    let slope = 18.16f64.to_radians();
    assert!((n[0] + slope.sin()).abs() < 1e-12, "{plane}");
    assert!(n[1].abs() < 1e-12 && (n[2] - slope.cos()).abs() < 1e-12);
    // the point under the origin lies on the plane: (p - (0, 0, h)) . n = 0
    let p = vec3(&plane["point"]);
    assert!((p[0] * n[0] + p[1] * n[1] + (p[2] + 0.2817) * n[2]).abs() < 1e-12);
    assert_eq!(plane["friction"], 0.8);
    assert_eq!(plane["max_rebound_fraction"], 0.2);
    assert_eq!(plane["rest_within_s"], 10.0);
    // the scenario as run keeps its own [ground] too
    assert_eq!(ep["scenario"]["ground"]["slope_deg"], 18.16);

    let mut first_contact = None;
    let mut phases = Vec::new();
    let mut max_force = 0.0f64;
    let end = loop {
        let m = v.recv().await;
        if m["type"] == "end" {
            break m;
        }
        assert_eq!(m["type"], "frame", "{m}");
        assert_eq!(m["episode"], id);
        let f = &m["frame"];
        let contacts = f["ground_contacts"].as_array().expect("ground_contacts");
        let force = f["ground_force_n"].as_f64().expect("ground_force_n");
        let phase = f["phase"].as_str().expect("phase").to_string();
        if first_contact.is_none() && !contacts.is_empty() {
            first_contact = Some(f["t"].as_f64().unwrap());
        }
        if contacts.is_empty() {
            assert_eq!(force, 0.0, "no force without a contact: {f}");
        }
        max_force = max_force.max(force);
        if phases.last() != Some(&phase) {
            phases.push(phase);
        }
    };
    assert_eq!(end["episode"], id);
    assert_eq!(end["dropped"], 0, "a fast loopback reader loses nothing");
    assert_eq!(phases[0], "flight", "{phases:?}");
    assert_eq!(phases[1], "landing", "{phases:?}");
    assert!(max_force > 0.0, "the ground pushed");
    let td = &end["summary"]["touchdown"];
    let t0 = first_contact.expect("the robot touched the ground");
    assert!(
        (td["contact_s"].as_f64().unwrap() - t0).abs() < 1e-9,
        "{td}"
    );
    // 0.49 m/s down, the slope's normal a little off the vertical
    let impact = td["impact_speed_mps"].as_f64().unwrap();
    assert!(impact > 0.3 && impact < 0.6, "{td}");
    for key in [
        "feet_first",
        "landed",
        "max_rebound_speed_mps",
        "error_at_contact_deg",
        "body_contact_steps",
        "rest_after_s",
    ] {
        assert!(td.get(key).is_some(), "{key} in {td}");
    }
    // at rest in the frames' phases exactly when the summary says so
    assert_eq!(
        phases.last().map(String::as_str) == Some("rest"),
        !td["rest_after_s"].is_null(),
        "{phases:?} {td}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn free_flight_sends_no_ground() {
    let addr = start().await;
    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "pitch", "policy": "zero", "speed": 10, "paused": true}))
        .await;
    assert!(ep.get("ground_plane").is_none(), "{ep}");
    v.send(json!({"type": "step"})).await;
    let m = loop {
        let m = v.recv().await;
        if m["type"] == "frame" {
            break m;
        }
    };
    assert!(m["frame"].get("phase").is_none(), "{m}");
}
