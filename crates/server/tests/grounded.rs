//! A grounded scenario over the WebSocket: the episode message carries its ground plane
//! (with a rough ground's rocks), the frames their ground contacts, force and phase, and
//! the end message the touchdown summary, consistent with the frames sent.

mod common;

use astrodog_sim::{Robot, Rock, Scenario};
use common::{get_json, repo, start, Viewer};
use serde_json::{json, Value};

/// The rocks a ground plane message carries (none when the key is absent).
fn rocks(plane: &Value) -> Vec<Rock> {
    match plane.get("rocks") {
        None => Vec::new(),
        Some(r) => serde_json::from_value(r.clone()).unwrap_or_else(|e| panic!("{e}: {r}")),
    }
}

/// Asserts that a message's rocks are `want`, one by one: each number the same double
/// (within an ulp or two: serde_json's reader, unlike its writer and a browser's,
/// does not always round to the nearest).
fn assert_rocks(plane: &Value, want: &[Rock]) {
    let got = rocks(plane);
    assert_eq!(got.len(), want.len(), "rocks sent");
    let same = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * b.abs().max(1e-300);
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let ok = (0..3).all(|i| same(g.centre[i], w.centre[i]))
            && same(g.radius_m, w.radius_m)
            && same(g.height_m, w.height_m);
        assert!(ok, "rock {k}: sent {g:?}, laid {w:?}");
    }
}

/// The rocks of a simulator built for `sc`, as every command builds it.
fn sim_rocks(sc: &Scenario) -> Vec<Rock> {
    sc.build_sim(&Robot::a1(), None)
        .expect("the scenario builds")
        .rocks()
        .to_vec()
}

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
    // a bare plane has no rocks: the key is left out
    assert!(fl["ground_plane"].get("rocks").is_none(), "{fl}");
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
    assert!(plane.get("rocks").is_none(), "a bare slope: {plane}");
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rough_ground_sends_the_rocks_its_simulator_laid() {
    let addr = start().await;
    let sc = Scenario::from_file(repo().join("tests/scenarios/hop_rough.toml")).expect("loads");
    let want = sim_rocks(&sc);
    assert!(want.len() > 100, "a rough ground: {} rocks", want.len());
    // the listing: the rocks of an episode from the scenario's own start, in full precision
    let scenarios = get_json(addr, "/api/scenarios").await;
    let listed = scenarios
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == "hop_rough")
        .unwrap_or_else(|| panic!("hop_rough listed: {scenarios}"));
    assert_rocks(&listed["ground_plane"], &want);
    assert_eq!(vec3(&listed["ground_plane"]["normal"]), [0.0, 0.0, 1.0]);

    // the episode message: the rocks of the episode's own simulator
    let mut v = Viewer::connect(addr).await;
    let ep = v
        .start(json!({"scenario": "hop_rough", "policy": "zero", "speed": 10, "paused": true}))
        .await;
    let plane = &ep["ground_plane"];
    assert_rocks(plane, &want);
    // as JSON: a world point of the plane, the footprint's radius and the height
    let first = &plane["rocks"][0];
    assert_eq!(first.as_object().map(|o| o.len()), Some(3), "{first}");
    assert_eq!(vec3(&first["centre"]).len(), 3);
    assert!(
        first["radius_m"].is_f64() && first["height_m"].is_f64(),
        "{first}"
    );
    for r in rocks(plane) {
        assert!(r.centre[2].abs() < 1e-12, "on the level plane: {r:?}");
        assert!(
            r.radius_m > r.height_m && r.height_m > 0.0 && r.height_m <= 0.05,
            "{r:?}"
        );
    }

    // another start lays its own rocks (clear of the links that start near the ground):
    // the episode's, not the listing's
    let ep = v
        .start(
            json!({"scenario": "hop_rough", "policy": "zero", "paused": true,
                      "initial_attitude_deg": [0.0, 0.0, 45.0]}),
        )
        .await;
    let mut turned = sc.clone();
    turned.initial.attitude_deg = [0.0, 0.0, 45.0];
    let want_turned = sim_rocks(&turned);
    assert_rocks(&ep["ground_plane"], &want_turned);
    assert_ne!(want_turned, want, "the start moves the clearing");
}
