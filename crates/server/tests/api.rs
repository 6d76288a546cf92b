//! The HTTP side against a real server on a loopback port: health, the catalog, the
//! robot description from the URDF, and static files from web/ only.

mod common;

use astrodog_sim::{Robot, Shape, JOINT_NAMES};
use common::{get, get_json, start};

#[tokio::test]
async fn health_reports_ok_and_counts() {
    let addr = start().await;
    let h = get_json(addr, "/api/health").await;
    assert_eq!(h["status"], "ok");
    assert_eq!(h["viewers"], 0);
    assert_eq!(h["episodes_running"], 0);
}

#[tokio::test]
async fn scenarios_are_the_repository_files_with_their_settings() {
    let addr = start().await;
    let s = get_json(addr, "/api/scenarios").await;
    let ids: Vec<&str> = s
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["id"].as_str().unwrap())
        .collect();
    for id in [
        "airbearing",
        "cat_righting",
        "pitch",
        "roll",
        "yaw",
        "zero_g",
    ] {
        assert!(ids.contains(&id), "{id} missing from {ids:?}");
    }
    let pitch = s
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["id"] == "pitch")
        .unwrap();
    assert_eq!(pitch["initial"]["attitude_deg"][1], 140.0);
    assert_eq!(pitch["control_hz"], 240.0);
    assert_eq!(pitch["num_steps"], 1920);
    assert_eq!(pitch["success"]["tolerance_deg"], 10.0);
    let air = s
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["id"] == "airbearing")
        .unwrap();
    assert_eq!(air["planar"], true);
}

#[tokio::test]
async fn policies_list_the_zero_policy_and_every_script() {
    let addr = start().await;
    let p = get_json(addr, "/api/policies").await;
    let p = p.as_array().unwrap();
    assert_eq!(p[0]["id"], "zero");
    assert_eq!(p[0]["available"], true);
    for script in ["cat_righting", "vigorous", "limits", "cross_left_legs"] {
        let id = format!("script/{script}");
        let e = p
            .iter()
            .find(|x| x["id"] == id.as_str())
            .unwrap_or_else(|| panic!("{id}"));
        assert_eq!(e["kind"], "script");
        assert_eq!(e["available"], true);
    }
}

#[tokio::test]
async fn trained_policy_files_are_listed_with_why_they_cannot_run() {
    let dir = std::env::temp_dir().join(format!("astrodog-policies-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("pitch.safetensors"), b"not yet").unwrap();
    std::fs::write(dir.join("README.md"), b"ignored").unwrap();
    let mut cfg = common::config();
    cfg.policies_dir = dir.clone();
    let addr = common::start_with(cfg).await;
    let p = get_json(addr, "/api/policies").await;
    let t: Vec<_> = p
        .as_array()
        .unwrap()
        .iter()
        .filter(|x| x["kind"] == "trained")
        .collect();
    assert_eq!(t.len(), 1, "{p}");
    assert_eq!(t[0]["id"], "policy/pitch");
    assert_eq!(t[0]["available"], false);
    assert!(t[0]["reason"].as_str().unwrap().contains("not supported"));
    let mut v = common::Viewer::connect(addr).await;
    v.send(serde_json::json!({"type":"start","scenario":"pitch","policy":"policy/pitch"}))
        .await;
    let msg = v.expect_error("policy_unavailable").await;
    assert!(msg.contains("policy/pitch"), "{msg}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[tokio::test]
async fn the_robot_description_is_the_urdf() {
    let addr = start().await;
    let d = get_json(addr, "/api/robot").await;
    let robot = Robot::a1();
    let links = d["links"].as_array().unwrap();
    assert_eq!(links.len(), robot.links.len());
    for (l, r) in links.iter().zip(&robot.links) {
        assert_eq!(l["name"], r.name.as_str());
        assert_eq!(l["mass"], r.inertial.mass);
        assert_eq!(l["collision"].as_array().unwrap().len(), r.collision.len());
        assert_eq!(l["visual"].as_array().unwrap().len(), r.visual.len());
        for (g, rg) in l["visual"].as_array().unwrap().iter().zip(&r.visual) {
            assert_eq!(g["shape"], serde_json::to_value(&rg.shape).unwrap());
            assert_eq!(g["origin"]["quat_wxyz"].as_array().unwrap().len(), 4);
        }
    }
    let trunk = &links[0];
    assert!(trunk["parent"].is_null());
    assert_eq!(
        serde_json::to_value(Shape::Box {
            size: [0.267, 0.194, 0.114]
        })
        .unwrap(),
        trunk["collision"][0]["shape"]
    );
    let names: Vec<&str> = d["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names, JOINT_NAMES.to_vec());
    for (j, l) in d["joints"].as_array().unwrap().iter().zip(&robot.limits) {
        assert_eq!(j["lower"], l.lower);
        assert_eq!(j["upper"], l.upper);
        assert_eq!(j["effort"], l.effort);
        assert_eq!(j["velocity"], l.velocity);
    }
    // every actuated joint is named on the link it moves
    let actuated: Vec<usize> = links
        .iter()
        .filter_map(|l| l["joint"]["actuated"].as_u64().map(|k| k as usize))
        .collect();
    assert_eq!(actuated.len(), 12);
}

#[tokio::test]
async fn the_page_and_its_modules_are_served_from_web() {
    let addr = start().await;
    let (code, head, body) = get(addr, "/").await;
    assert_eq!(code, 200);
    assert!(
        head.to_lowercase().contains("content-type: text/html"),
        "{head}"
    );
    assert!(
        body.contains("<html") || body.contains("<!doctype"),
        "{body}"
    );
    let (code, head, _) = get(addr, "/src/main.js").await;
    assert_eq!(code, 200, "{head}");
    assert!(
        head.to_lowercase().contains("javascript"),
        "ES modules need a JavaScript type: {head}"
    );
}

#[tokio::test]
async fn no_path_outside_web_is_served() {
    let addr = start().await;
    for path in [
        "/../Cargo.toml",
        "/..%2fCargo.toml",
        "/%2e%2e/Cargo.toml",
        "/%2e%2e%2fCargo.toml",
        "/src/../../Cargo.toml",
        "/..\\Cargo.toml",
        "//etc/passwd",
        "/%2fetc%2fpasswd",
        "/....//Cargo.toml",
    ] {
        let (code, head, body) = get(addr, path).await;
        assert!(code == 404 || code == 400, "{path}: {head}");
        assert!(
            !body.contains("[workspace]") && !body.contains("root:"),
            "{path} leaked: {body}"
        );
    }
    let (code, _, body) = get(addr, "/api/nothing-here").await;
    assert_eq!(code, 404);
    assert!(body.contains("no such endpoint"), "{body}");
}
