//! Routes: the JSON endpoints, the WebSocket and the static page.

use std::net::SocketAddr;
use std::sync::Arc;

use axum::body::Body;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde_json::json;
use tower_http::services::ServeFile;

use crate::AppState;

/// The server's routes: every request, the WebSocket's included, passes the Host check
/// first.
pub fn router(app: Arc<AppState>) -> Router {
    Router::new()
        .route("/api/health", get(health))
        .route("/api/scenarios", get(scenarios))
        .route("/api/policies", get(policies))
        .route("/api/robot", get(robot))
        .route("/api/stats", get(stats))
        .route(crate::TRAJECTORIES_PATH, get(trajectories))
        .route("/api/trajectories/{*name}", get(trajectory_file))
        .route("/api/{*rest}", get(no_such_endpoint))
        .route("/ws", get(ws))
        .fallback(static_file)
        .layer(middleware::from_fn_with_state(app.clone(), check_host))
        .with_state(app)
}

/// The `Host` values this server answers to: the bound address, the loopback names with
/// its port, and the names allowed by `--allow-host` (with the port when they give none).
pub fn allowed_hosts(bound: SocketAddr, extra: &[String]) -> Vec<String> {
    let port = bound.port();
    let mut hosts: Vec<String> = ["localhost", "127.0.0.1", "[::1]"]
        .iter()
        .map(|h| format!("{h}:{port}"))
        .collect();
    if !bound.ip().is_unspecified() {
        hosts.push(bound.to_string());
    }
    for name in extra {
        let name = name.trim().to_ascii_lowercase();
        // `name:port` and `[v6]:port` carry a port; a bare name or `[v6]` gets ours
        let has_port = match name.rsplit_once(':') {
            Some((h, p)) => p.parse::<u16>().is_ok() && (!h.contains(':') || h.ends_with(']')),
            None => false,
        };
        hosts.push(if has_port {
            name
        } else {
            format!("{name}:{port}")
        });
    }
    if port == 80 {
        // a browser leaves the default port out of Host
        let bare: Vec<String> = hosts
            .iter()
            .filter_map(|h| h.strip_suffix(":80").map(String::from))
            .collect();
        hosts.extend(bare);
    }
    hosts.sort();
    hosts.dedup();
    hosts
}

/// Refuses a request whose `Host` is not this server's: a page on a name rebound to
/// 127.0.0.1 (DNS rebinding) sends its own name, which no Origin check can tell apart.
async fn check_host(State(app): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .map(str::to_ascii_lowercase);
    match host {
        Some(h) if app.allowed_hosts.contains(&h) => next.run(req).await,
        other => {
            let shown = other.map_or("none".into(), |h| format!("{h:?}"));
            (
                StatusCode::FORBIDDEN,
                format!(
                    "Host {shown} is not this server's: open {} (or start astrodog serve with --allow-host NAME)\n",
                    crate::url_for(app.bound)
                ),
            )
                .into_response()
        }
    }
}

/// A file of the page, when the path resolves inside the web folder.
async fn static_file(State(app): State<Arc<AppState>>, req: Request) -> Response {
    if req.method() != Method::GET && req.method() != Method::HEAD {
        return (StatusCode::METHOD_NOT_ALLOWED, "only GET and HEAD\n").into_response();
    }
    let Some(path) = app.web.resolve(req.uri().path()) else {
        return (StatusCode::NOT_FOUND, "not found\n").into_response();
    };
    serve_file(path, req).await
}

/// A resolved file as the answer to `req` (ranges, conditional requests, content type).
async fn serve_file(path: std::path::PathBuf, req: Request) -> Response {
    match ServeFile::new(path).try_call(req).await {
        Ok(res) => res.map(Body::new),
        Err(e) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("cannot read the file: {e}\n"),
        )
            .into_response(),
    }
}

async fn health(State(app): State<Arc<AppState>>) -> impl IntoResponse {
    let s = app.stats.snapshot();
    let mut v = json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "viewers": s.viewers,
        "episodes_running": s.episodes_running,
    });
    // the page reads this before its modules load, to say what is missing
    let missing = app.web.missing_packages();
    if !missing.is_empty() {
        v["missing_packages"] = json!(missing);
        v["install"] = json!(app.web.install_command());
    }
    Json(v)
}

async fn scenarios(State(app): State<Arc<AppState>>) -> impl IntoResponse {
    Json(app.catalog.scenarios())
}

async fn policies(State(app): State<Arc<AppState>>) -> impl IntoResponse {
    Json(app.catalog.policies())
}

async fn robot(State(app): State<Arc<AppState>>) -> impl IntoResponse {
    Json(app.robot_desc.clone())
}

async fn stats(State(app): State<Arc<AppState>>) -> impl IntoResponse {
    Json(app.stats.snapshot())
}

/// The trajectory files, `[]` when the server was started without `--trajectories`.
async fn trajectories(State(app): State<Arc<AppState>>) -> Response {
    let Some(dir) = app.trajectories.clone() else {
        return Json(json!([])).into_response();
    };
    match tokio::task::spawn_blocking(move || dir.list()).await {
        Ok(list) => Json(list).into_response(),
        Err(e) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("cannot list the trajectories: {e}\n"),
        )
            .into_response(),
    }
}

/// One trajectory file, when its name resolves inside the trajectory folder.
async fn trajectory_file(State(app): State<Arc<AppState>>, req: Request) -> Response {
    let rest = req
        .uri()
        .path()
        .strip_prefix(crate::TRAJECTORIES_PATH)
        .unwrap_or("");
    let Some(path) = app.trajectories.as_ref().and_then(|d| d.resolve(rest)) else {
        return (
            StatusCode::NOT_FOUND,
            Json(json!({"error": "no such trajectory; see /api/trajectories"})),
        )
            .into_response();
    };
    serve_file(path, req).await
}

async fn no_such_endpoint() -> impl IntoResponse {
    (
        StatusCode::NOT_FOUND,
        Json(
            json!({"error": "no such endpoint; see /api/health, /api/scenarios, /api/policies, /api/robot, /api/stats, /api/trajectories"}),
        ),
    )
}

/// Whether a browser's `Origin` names this server: a page on another site must not
/// drive simulations here. Clients that send no Origin (not browsers) are let in.
fn same_origin(headers: &HeaderMap) -> bool {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return true;
    };
    let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    let origin = origin.to_str().ok().and_then(|o| o.split_once("://"));
    matches!((origin, host), (Some((_, o)), Some(h)) if o.eq_ignore_ascii_case(h))
}

async fn ws(
    State(app): State<Arc<AppState>>,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Response {
    if !same_origin(&headers) {
        return (
            StatusCode::FORBIDDEN,
            "cross-origin WebSocket refused: open the page from this server",
        )
            .into_response();
    }
    upgrade
        .max_message_size(app.limits.max_frame_bytes)
        .max_frame_size(app.limits.max_frame_bytes)
        .on_upgrade(move |socket| crate::session::run(socket, app))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(origin: Option<&str>, host: &str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, host.parse().unwrap());
        if let Some(o) = origin {
            h.insert(header::ORIGIN, o.parse().unwrap());
        }
        h
    }

    #[test]
    fn the_bound_address_loopback_names_and_allowed_names_are_accepted_hosts() {
        let h = allowed_hosts(
            "127.0.0.1:8080".parse().unwrap(),
            &[
                "Dog.example".into(),
                "10.0.0.2:9000".into(),
                "[fd00::1]".into(),
            ],
        );
        for ok in [
            "localhost:8080",
            "127.0.0.1:8080",
            "[::1]:8080",
            "dog.example:8080",
            "10.0.0.2:9000",
            "[fd00::1]:8080",
        ] {
            assert!(h.contains(&ok.to_string()), "{ok} in {h:?}");
        }
        for bad in [
            "evil.example:8080",
            "localhost",
            "localhost:9999",
            "dog.example",
        ] {
            assert!(!h.contains(&bad.to_string()), "{bad} in {h:?}");
        }
        let any = allowed_hosts("0.0.0.0:80".parse().unwrap(), &[]);
        assert!(
            any.contains(&"localhost".to_string()) && !any.contains(&"0.0.0.0:80".to_string()),
            "{any:?}"
        );
    }

    #[test]
    fn only_pages_of_this_server_may_open_the_socket() {
        assert!(same_origin(&headers(None, "127.0.0.1:8080")));
        assert!(same_origin(&headers(
            Some("http://127.0.0.1:8080"),
            "127.0.0.1:8080"
        )));
        assert!(!same_origin(&headers(
            Some("http://evil.example"),
            "127.0.0.1:8080"
        )));
        assert!(!same_origin(&headers(Some("null"), "127.0.0.1:8080")));
        assert!(!same_origin(&headers(
            Some("http://127.0.0.1:9999"),
            "127.0.0.1:8080"
        )));
    }
}
