//! Counters of the server as a whole, served at `/api/stats`: viewers, episodes, frames
//! sent and dropped, and the latency from simulation to socket.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;

/// How many recent latencies the percentiles are taken over.
const LATENCY_WINDOW: usize = 16_384;

/// Server-wide counters; cheap to update from every thread.
#[derive(Default)]
pub struct Stats {
    viewers: AtomicUsize,
    episodes_running: AtomicUsize,
    episodes_started: AtomicU64,
    frames_sent: AtomicU64,
    frames_dropped: AtomicU64,
    connections: AtomicUsize,
    connection_cap_hits: AtomicU64,
    /// Microseconds from a frame leaving the simulator to its write to the socket.
    latency_us: Mutex<VecDeque<u32>>,
}

/// `/api/stats`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct StatsSnapshot {
    /// Open viewer connections.
    pub viewers: usize,
    /// Episodes whose simulation thread is alive.
    pub episodes_running: usize,
    /// Episodes started since the server started.
    pub episodes_started: u64,
    /// Frames written to sockets.
    pub frames_sent: u64,
    /// Frames dropped for viewers that did not keep up.
    pub frames_dropped: u64,
    /// Open HTTP connections (WebSockets leave this count once upgraded).
    pub connections: usize,
    /// Times a connection arrived with every connection slot taken.
    pub connection_cap_hits: u64,
    /// Latency from simulation to socket over the recent frames (ms).
    pub latency_ms: LatencySummary,
}

/// Percentiles of recent latencies (ms); zero before any frame.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LatencySummary {
    /// How many frames these are taken over.
    pub samples: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

/// Holds a count up while alive.
pub struct Gauge {
    stats: Arc<Stats>,
    which: fn(&Stats) -> &AtomicUsize,
}

impl Drop for Gauge {
    fn drop(&mut self) {
        (self.which)(&self.stats).fetch_sub(1, Ordering::Relaxed);
    }
}

impl Stats {
    fn gauge(self: &Arc<Self>, which: fn(&Stats) -> &AtomicUsize) -> Gauge {
        which(self).fetch_add(1, Ordering::Relaxed);
        Gauge {
            stats: self.clone(),
            which,
        }
    }

    /// Counts a viewer while the returned guard lives.
    pub fn viewer(self: &Arc<Self>) -> Gauge {
        self.gauge(|s| &s.viewers)
    }

    /// Counts a running episode while the returned guard lives.
    pub fn episode(self: &Arc<Self>) -> Gauge {
        self.episodes_started.fetch_add(1, Ordering::Relaxed);
        self.gauge(|s| &s.episodes_running)
    }

    /// Counts an open HTTP connection while the returned guard lives.
    pub fn connection(self: &Arc<Self>) -> Gauge {
        self.gauge(|s| &s.connections)
    }

    /// A connection arrived while every connection slot was taken.
    pub fn connection_cap_hit(&self) {
        self.connection_cap_hits.fetch_add(1, Ordering::Relaxed);
    }

    /// Open viewer connections.
    pub fn viewers(&self) -> usize {
        self.viewers.load(Ordering::Relaxed)
    }

    /// A frame written to a socket after `latency`.
    pub fn frame_sent(&self, latency: Duration) {
        self.frames_sent.fetch_add(1, Ordering::Relaxed);
        let us = latency.as_micros().min(u32::MAX as u128) as u32;
        let mut w = self.latency_us.lock().unwrap_or_else(|e| e.into_inner());
        if w.len() == LATENCY_WINDOW {
            w.pop_front();
        }
        w.push_back(us);
    }

    /// A frame dropped for a slow viewer.
    pub fn frame_dropped(&self) {
        self.frames_dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// The counters now.
    pub fn snapshot(&self) -> StatsSnapshot {
        let mut lat: Vec<u32> = self
            .latency_us
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .copied()
            .collect();
        lat.sort_unstable();
        let pct = |p: f64| -> f64 {
            if lat.is_empty() {
                return 0.0;
            }
            let i = ((lat.len() - 1) as f64 * p).round() as usize;
            lat[i] as f64 / 1000.0
        };
        StatsSnapshot {
            viewers: self.viewers(),
            episodes_running: self.episodes_running.load(Ordering::Relaxed),
            episodes_started: self.episodes_started.load(Ordering::Relaxed),
            frames_sent: self.frames_sent.load(Ordering::Relaxed),
            frames_dropped: self.frames_dropped.load(Ordering::Relaxed),
            connections: self.connections.load(Ordering::Relaxed),
            connection_cap_hits: self.connection_cap_hits.load(Ordering::Relaxed),
            latency_ms: LatencySummary {
                samples: lat.len(),
                p50: pct(0.5),
                p99: pct(0.99),
                max: pct(1.0),
            },
        }
    }
}
