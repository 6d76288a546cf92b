//! `--trajectories DIR`: the folder's trajectory files listed at `/api/trajectories`
//! and fetched one by one, nothing outside the folder served, a bad folder refused at
//! start.

mod common;

use std::path::{Path, PathBuf};

use astrodog_server::{Server, ServerError};
use common::{config, get, get_json, start_with};

/// A fresh folder holding two trajectories (one in a subfolder), a file that is not
/// JSON, a hidden file, and a secret beside the folder.
fn folder(name: &str) -> (PathBuf, PathBuf) {
    let base = std::env::temp_dir().join(format!("astrodog-traj-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let dir = base.join("runs");
    std::fs::create_dir_all(dir.join("sweep a")).unwrap();
    std::fs::write(
        dir.join("pitch.json"),
        r#"{"format":"astrodog-trajectory/1","frames":[]}"#,
    )
    .unwrap();
    std::fs::write(dir.join("sweep a/tumble 10.json"), "{}").unwrap();
    std::fs::write(dir.join("notes.txt"), "not a trajectory").unwrap();
    std::fs::write(dir.join(".hidden.json"), "{}").unwrap();
    std::fs::write(base.join("secret.json"), r#"{"secret":true}"#).unwrap();
    (base, dir)
}

async fn serve(dir: &Path) -> std::net::SocketAddr {
    let mut cfg = config();
    cfg.trajectories_dir = Some(dir.to_path_buf());
    start_with(cfg).await
}

#[tokio::test]
async fn the_listing_names_every_json_file_with_its_url_and_size() {
    let (base, dir) = folder("list");
    let addr = serve(&dir).await;
    let list = get_json(addr, "/api/trajectories").await;
    let list = list.as_array().unwrap();
    let names: Vec<&str> = list.iter().map(|e| e["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["pitch.json", "sweep a/tumble 10.json"]);
    assert_eq!(list[0]["url"], "/api/trajectories/pitch.json");
    assert_eq!(
        list[1]["url"],
        "/api/trajectories/sweep%20a/tumble%2010.json"
    );
    assert_eq!(list[0]["bytes"], 46);
    assert!(list[0]["modified_s"].as_u64().unwrap() > 1_600_000_000);
    std::fs::remove_dir_all(base).unwrap();
}

#[tokio::test]
async fn each_listed_file_is_fetched_as_json() {
    let (base, dir) = folder("fetch");
    let addr = serve(&dir).await;
    let v = get_json(addr, "/api/trajectories/pitch.json").await;
    assert_eq!(v["format"], "astrodog-trajectory/1");
    let v = get_json(addr, "/api/trajectories/sweep%20a/tumble%2010.json").await;
    assert!(v.as_object().unwrap().is_empty());
    std::fs::remove_dir_all(base).unwrap();
}

#[tokio::test]
async fn paths_outside_the_folder_and_other_files_are_refused() {
    let (base, dir) = folder("escape");
    #[cfg(unix)]
    std::os::unix::fs::symlink(base.join("secret.json"), dir.join("link.json")).unwrap();
    let addr = serve(&dir).await;
    for path in [
        "/api/trajectories/../secret.json",
        "/api/trajectories/%2e%2e/secret.json",
        "/api/trajectories/sweep%20a/%2E%2E/%2E%2E/secret.json",
        "/api/trajectories/..%2fsecret.json",
        "/api/trajectories/link.json",
        "/api/trajectories/notes.txt",
        "/api/trajectories/.hidden.json",
        "/api/trajectories/sweep%20a",
        "/api/trajectories/nope.json",
        "/api/trajectories/%zz.json",
        "/api/trajectories/",
    ] {
        let (code, _, body) = get(addr, path).await;
        assert_eq!(code, 404, "{path}: {body}");
        assert!(!body.contains("secret"), "{path}: {body}");
    }
    let list = get_json(addr, "/api/trajectories").await;
    let names: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    assert!(!names.contains(&"link.json"), "{names:?}");
    std::fs::remove_dir_all(base).unwrap();
}

#[tokio::test]
async fn without_a_folder_the_listing_is_empty_and_nothing_is_served() {
    let addr = start_with(config()).await;
    let list = get_json(addr, "/api/trajectories").await;
    assert_eq!(list, serde_json::json!([]));
    let (code, _, _) = get(addr, "/api/trajectories/pitch.json").await;
    assert_eq!(code, 404);
}

#[tokio::test]
async fn the_listing_obeys_the_host_check() {
    let (base, dir) = folder("host");
    let addr = serve(&dir).await;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /api/trajectories/pitch.json HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut buf = String::new();
    s.read_to_string(&mut buf).await.unwrap();
    assert!(buf.starts_with("HTTP/1.1 403"), "{buf}");
    assert!(!buf.contains("astrodog-trajectory"), "{buf}");
    std::fs::remove_dir_all(base).unwrap();
}

#[tokio::test]
async fn a_missing_folder_or_a_file_is_refused_at_start_in_one_line() {
    let mut cfg = config();
    cfg.trajectories_dir = Some(PathBuf::from("no/such/folder"));
    let Err(e) = Server::bind(cfg).await else {
        panic!("a missing folder binds");
    };
    assert!(matches!(e, ServerError::TrajectoriesDir { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "trajectories folder no/such/folder: no such folder"
    );
    let mut cfg = config();
    cfg.trajectories_dir = Some(common::repo().join("README.md"));
    let e = Server::bind(cfg).await.err().expect("a file is refused");
    assert!(e.to_string().ends_with("README.md: not a folder"), "{e}");
    assert!(!e.to_string().contains('\n'));
}
