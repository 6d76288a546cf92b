//! astrodog-server: the browser visualiser's server.
//!
//! `astrodog serve` binds an axum server (loopback by default) that serves the page in
//! `web/`, JSON endpoints (`/api/health`, `/api/scenarios`, `/api/policies`,
//! `/api/robot`, `/api/stats`, `/api/trajectories`) and a WebSocket (`/ws`) on which each viewer runs its
//! own episode. Episodes run through astrodog-env's one runner; the server is only a
//! frame sink (see [`protocol`] for the messages).
//!
//! Each viewer's episode runs on its own thread, paced to the viewer's playback speed,
//! and hands frames to a bounded per-viewer queue: a viewer that reads too slowly loses
//! its oldest frames and never holds up a simulation, its own or another's.

#![warn(missing_docs)]

mod catalog;
mod conn;
mod episode;
mod error;
mod http;
mod outbox;
pub mod protocol;
mod robot_desc;
mod session;
mod stats;
mod trajectories;
mod web_root;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::Duration;

use astrodog_sim::Robot;

pub use catalog::{
    Catalog, NoTrainedPolicies, PolicyInfo, PolicyLoader, PolicySource, ScenarioInfo,
    SCRIPT_PREFIX, TRAINED_PREFIX, ZERO_POLICY,
};
pub use error::{ClientError, ErrorCode, ServerError};
pub use http::allowed_hosts;
pub use robot_desc::RobotDescription;
pub use stats::{LatencySummary, Stats, StatsSnapshot};
pub use trajectories::{TrajectoryDir, TrajectoryEntry, TRAJECTORIES_PATH};
pub use web_root::{WebRoot, PAGE_PACKAGES};

/// The address `astrodog serve` binds by default: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";

/// What the server protects itself with.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Viewers connected at once; one more is told the server is busy.
    pub max_viewers: usize,
    /// Frames buffered per viewer before the oldest is dropped.
    pub frame_buffer: usize,
    /// Largest viewer message answered with anything but `too_large` (bytes).
    pub max_message_bytes: usize,
    /// Largest message read at all; a larger one closes the connection (bytes).
    pub max_frame_bytes: usize,
    /// Viewer messages a second, on average.
    pub messages_per_s: f64,
    /// Burst of viewer messages allowed above the average.
    pub message_burst: f64,
    /// A socket write that takes longer than this drops the viewer.
    pub send_timeout: Duration,
    /// HTTP connections open at once; at the cap, idle ones are closed to make room.
    pub max_connections: usize,
    /// Time to send a request's headers, and the longest wait between keep-alive
    /// requests; a connection that takes longer is closed.
    pub header_read_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_viewers: 64,
            frame_buffer: 256,
            max_message_bytes: 4096,
            max_frame_bytes: 64 * 1024,
            messages_per_s: 20.0,
            message_burst: 40.0,
            send_timeout: Duration::from_secs(20),
            max_connections: 512,
            header_read_timeout: Duration::from_secs(10),
        }
    }
}

/// Where the server finds its files, and its limits.
pub struct ServerConfig {
    /// Address to bind.
    pub addr: SocketAddr,
    /// The page (`index.html` and its modules); nothing outside it is served.
    pub web_dir: PathBuf,
    /// Scenario files (`*.toml`).
    pub scenarios_dir: PathBuf,
    /// Script files (`*.toml`), offered as policies `script/NAME`.
    pub scripts_dir: PathBuf,
    /// Trained policies (`*.safetensors`), offered as `policy/NAME`.
    pub policies_dir: PathBuf,
    /// Trajectory files (`*.json`) offered for replay at `/api/trajectories`
    /// (`--trajectories`); none when absent.
    pub trajectories_dir: Option<PathBuf>,
    /// The robot.
    pub robot: Robot,
    /// Loads trained policies.
    pub policy_loader: Arc<dyn PolicyLoader>,
    /// Limits.
    pub limits: Limits,
    /// `Host` names accepted besides the bound address and the loopback names
    /// (`--allow-host`); `NAME` alone means `NAME:PORT` of the bound port.
    pub allowed_hosts: Vec<String>,
}

impl ServerConfig {
    /// The repository's layout relative to `root`, the shipped robot and default limits.
    pub fn in_repo(root: impl Into<PathBuf>, addr: SocketAddr) -> Self {
        let root = root.into();
        Self {
            addr,
            web_dir: root.join("web"),
            scenarios_dir: root.join("tests/scenarios"),
            scripts_dir: root.join("tests/scenarios/scripts"),
            policies_dir: root.join("policies"),
            trajectories_dir: None,
            robot: Robot::a1(),
            policy_loader: Arc::new(NoTrainedPolicies),
            limits: Limits::default(),
            allowed_hosts: Vec::new(),
        }
    }
}

/// State shared by every request and viewer.
struct AppState {
    catalog: Catalog,
    robot: Arc<Robot>,
    robot_desc: RobotDescription,
    policy_loader: Arc<dyn PolicyLoader>,
    limits: Limits,
    stats: Arc<Stats>,
    next_episode: AtomicU64,
    shutdown: tokio::sync::watch::Receiver<bool>,
    /// The address bound, for messages.
    bound: SocketAddr,
    /// Accepted `Host` values, lower case.
    allowed_hosts: Vec<String>,
    /// The page's folder.
    web: WebRoot,
    /// The trajectory folder, when one was given.
    trajectories: Option<TrajectoryDir>,
}

/// A bound server, ready to run.
pub struct Server {
    listener: tokio::net::TcpListener,
    router: axum::Router,
    app: Arc<AppState>,
    shutdown: tokio::sync::watch::Sender<bool>,
}

impl Server {
    /// Loads the catalog, checks the web folder and binds the address.
    pub async fn bind(cfg: ServerConfig) -> Result<Self, ServerError> {
        if !cfg.web_dir.join("index.html").is_file() {
            return Err(ServerError::WebDir { path: cfg.web_dir });
        }
        let web = WebRoot::new(&cfg.web_dir).map_err(|_| ServerError::WebDir {
            path: cfg.web_dir.clone(),
        })?;
        let trajectories = cfg
            .trajectories_dir
            .as_deref()
            .map(TrajectoryDir::new)
            .transpose()?;
        let catalog = Catalog::load(
            &cfg.robot,
            &cfg.scenarios_dir,
            &cfg.scripts_dir,
            &cfg.policies_dir,
            cfg.policy_loader.as_ref(),
        )?;
        let listener = tokio::net::TcpListener::bind(cfg.addr)
            .await
            .map_err(|source| ServerError::Bind {
                addr: cfg.addr,
                source,
            })?;
        let bound = listener.local_addr()?;
        let (tx, rx) = tokio::sync::watch::channel(false);
        let app = Arc::new(AppState {
            catalog,
            robot_desc: RobotDescription::new(&cfg.robot),
            robot: Arc::new(cfg.robot),
            policy_loader: cfg.policy_loader,
            limits: cfg.limits,
            stats: Arc::new(Stats::default()),
            next_episode: AtomicU64::new(0),
            shutdown: rx,
            bound,
            allowed_hosts: allowed_hosts(bound, &cfg.allowed_hosts),
            web,
            trajectories,
        });
        let router = http::router(app.clone());
        Ok(Self {
            listener,
            router,
            app,
            shutdown: tx,
        })
    }

    /// The address actually bound (the port chosen when binding port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.listener
            .local_addr()
            .expect("a bound listener has an address")
    }

    /// The page's npm packages that are not installed (the page cannot load without them).
    pub fn missing_packages(&self) -> Vec<&'static str> {
        self.app.web.missing_packages()
    }

    /// The server's counters.
    pub fn stats(&self) -> Arc<Stats> {
        self.app.stats.clone()
    }

    /// Serves until `signal` completes, then tells every viewer and stops.
    pub async fn run(
        self,
        signal: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServerError> {
        let tx = self.shutdown;
        let graceful = async move {
            signal.await;
            let _ = tx.send(true);
        };
        conn::serve(
            self.listener,
            self.router,
            &self.app.limits,
            self.app.stats.clone(),
            graceful,
            Duration::from_secs(5),
        )
        .await;
        Ok(())
    }
}

/// The URL to open for a bound address (loopback spelled as a browser expects).
pub fn url_for(addr: SocketAddr) -> String {
    let host = if addr.ip().is_unspecified() {
        "localhost".to_string()
    } else {
        match addr {
            SocketAddr::V4(a) => a.ip().to_string(),
            SocketAddr::V6(a) => format!("[{}]", a.ip()),
        }
    };
    format!("http://{host}:{}/", addr.port())
}

/// Binds, prints the address to open and serves until Ctrl-C, on its own runtime.
pub fn serve_blocking(cfg: ServerConfig) -> Result<(), ServerError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("astrodog-serve")
        .build()?;
    rt.block_on(async move {
        let server = Server::bind(cfg).await?;
        let addr = server.local_addr();
        let missing = server.missing_packages();
        if !missing.is_empty() {
            eprintln!(
                "warning: the page's npm packages are not installed ({}): the page cannot run until `{}`",
                missing.join(", "),
                server.app.web.install_command()
            );
        }
        if !addr.ip().is_loopback() {
            eprintln!(
                "warning: serving on {addr}, reachable from other machines: anyone who can reach it can run simulations here (an SSH tunnel to loopback is safer); Host names answered: {} (more with --allow-host)",
                server.app.allowed_hosts.join(", ")
            );
        }
        println!("astrodog serve: open {} (Ctrl-C to stop)", url_for(addr));
        server
            .run(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
    })
}
