//! The accept loop: HTTP/1.1 connections with a header-read timeout (which is also the
//! idle timeout between keep-alive requests) and a cap on connections open at once.
//!
//! axum's own `serve` sets neither, so a client could hold sockets for as long as it
//! liked and starve the process of file descriptors. Here each connection takes a slot
//! of a semaphore; a connection that finds every slot taken asks the open ones to close
//! once idle (a socket that never sent a byte closes at once, one mid-request after its
//! response) and waits for a slot, so idle sockets cannot lock out a real request. Running
//! out of file descriptors (a limit below the cap) is met the same way.

use std::future::Future;
use std::pin::pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::{watch, Semaphore};

use crate::stats::Stats;
use crate::Limits;

/// How long a connection that found the cap reached waits for a slot before it is dropped.
const SLOT_WAIT: Duration = Duration::from_secs(5);

/// Serves `router` on `listener` until `signal` completes, then asks every connection to
/// finish and waits (at most `grace`) for them.
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: &Limits,
    stats: Arc<Stats>,
    signal: impl Future<Output = ()>,
    grace: Duration,
) {
    let max = limits.max_connections.max(1);
    let slots = Arc::new(Semaphore::new(max));
    // bumped to ask every connection to close once idle
    let (drain, _) = watch::channel(0u64);
    let mut log = CapLog::default();
    let mut signal = pin!(signal);
    loop {
        let (tcp, _peer) = tokio::select! {
            _ = &mut signal => break,
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    if !matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionAborted | std::io::ErrorKind::ConnectionReset
                    ) {
                        // out of file descriptors (EMFILE) under a lower limit than the
                        // cap: make room the same way, then try again
                        stats.connection_cap_hit();
                        log.hit(|| format!("cannot accept a connection ({e})"));
                        drain.send_modify(|g| *g += 1);
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                    continue;
                }
            },
        };
        let slot = match slots.clone().try_acquire_owned() {
            Ok(s) => s,
            Err(_) => {
                stats.connection_cap_hit();
                log.hit(|| format!("{max} connections open, the cap (Limits::max_connections)"));
                drain.send_modify(|g| *g += 1);
                match tokio::time::timeout(SLOT_WAIT, slots.clone().acquire_owned()).await {
                    Ok(Ok(s)) => s,
                    // every slot busy with a request for that long: refuse this one
                    _ => continue,
                }
            }
        };
        // frames are small writes: without TCP_NODELAY, Nagle's algorithm and delayed
        // ACKs hold them back for up to 40 ms
        let _ = tcp.set_nodelay(true);
        let service = TowerToHyperService::new(router.clone());
        let mut drained = drain.subscribe();
        let gauge = stats.connection();
        let header_timeout = limits.header_read_timeout;
        tokio::spawn(async move {
            let _slot = slot;
            let _gauge = gauge;
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout);
            let mut conn = pin!(builder
                .serve_connection(TokioIo::new(tcp), service)
                .with_upgrades());
            let mut closing = false;
            loop {
                tokio::select! {
                    _ = conn.as_mut() => break,
                    _ = drained.changed(), if !closing => {
                        closing = true;
                        conn.as_mut().graceful_shutdown();
                    }
                }
            }
        });
    }
    drop(listener);
    drain.send_modify(|g| *g += 1);
    let _ = tokio::time::timeout(grace, slots.acquire_many(max as u32)).await;
}

/// The log line of a full house: once, then at most once a minute with a count, so a
/// flood of connections does not flood the log.
#[derive(Default)]
struct CapLog {
    last: Option<Instant>,
    since: u64,
}

impl CapLog {
    fn hit(&mut self, what: impl FnOnce() -> String) {
        self.since += 1;
        if self
            .last
            .is_some_and(|t| t.elapsed() < Duration::from_secs(60))
        {
            return;
        }
        let more = if self.since > 1 {
            format!(" ({} times since the last report)", self.since)
        } else {
            String::new()
        };
        eprintln!(
            "astrodog serve: {}: closing idle connections to make room{more}",
            what()
        );
        self.last = Some(Instant::now());
        self.since = 0;
    }
}
