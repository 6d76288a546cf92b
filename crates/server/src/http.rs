//! Routes: the JSON endpoints, the WebSocket and the static page.

use std::path::Path;
use std::sync::Arc;

use axum::extract::ws::WebSocketUpgrade;
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde_json::json;
use tower_http::services::ServeDir;

use crate::AppState;

/// The server's routes over `web_dir`.
pub fn router(app: Arc<AppState>, web_dir: &Path) -> Router {
    // ServeDir refuses `..` and absolute paths, so nothing outside web/ is reachable
    let files = ServeDir::new(web_dir).append_index_html_on_directories(true);
    Router::new()
        .route("/api/health", get(health))
        .route("/api/scenarios", get(scenarios))
        .route("/api/policies", get(policies))
        .route("/api/robot", get(robot))
        .route("/api/stats", get(stats))
        .route("/api/{*rest}", get(no_such_endpoint))
        .route("/ws", get(ws))
        .fallback_service(files)
        .with_state(app)
}

async fn health(State(app): State<Arc<AppState>>) -> impl IntoResponse {
    let s = app.stats.snapshot();
    Json(json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "viewers": s.viewers,
        "episodes_running": s.episodes_running,
    }))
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

async fn no_such_endpoint() -> impl IntoResponse {
    (
        StatusCode::NOT_FOUND,
        Json(
            json!({"error": "no such endpoint; see /api/health, /api/scenarios, /api/policies, /api/robot, /api/stats"}),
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
