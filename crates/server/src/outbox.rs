//! A viewer's outgoing queue: bounded, so a viewer that reads slowly loses old frames
//! and never holds up its simulation, while control messages keep their order.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use tokio::sync::Notify;

use crate::stats::Stats;

/// Control messages kept at most; past this a viewer that does not read loses the
/// newest (it cannot be reading them anyway).
const CONTROL_CAPACITY: usize = 64;

/// One message for the socket.
#[derive(Debug)]
pub enum Outgoing {
    /// A frame of episode `episode`, produced by the simulator at `produced`.
    Frame {
        /// The JSON text.
        text: String,
        /// When the simulator handed it over.
        produced: Instant,
    },
    /// Any other message (episode start and end, state, errors, pong).
    Control(String),
    /// Close the connection with a code and reason, then stop.
    Close(u16, String),
}

struct Inner {
    queue: VecDeque<Outgoing>,
    frames: usize,
    controls: usize,
    /// The episode whose frames are accepted; frames of any other are stale.
    episode: u64,
    dropped: u64,
    closed: bool,
}

/// The bounded queue between a viewer's simulation thread and its socket writer.
pub struct Outbox {
    inner: Mutex<Inner>,
    notify: Notify,
    frame_capacity: usize,
    stats: Arc<Stats>,
}

impl Outbox {
    /// A queue holding at most `frame_capacity` frames.
    pub fn new(frame_capacity: usize, stats: Arc<Stats>) -> Self {
        Self {
            inner: Mutex::new(Inner {
                queue: VecDeque::new(),
                frames: 0,
                controls: 0,
                episode: 0,
                dropped: 0,
                closed: false,
            }),
            notify: Notify::new(),
            frame_capacity: frame_capacity.max(1),
            stats,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // a panic elsewhere must not wedge the viewer: the queue stays consistent
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// From now on only frames of `episode` are accepted; queued frames of earlier
    /// episodes are discarded.
    pub fn begin_episode(&self, episode: u64) {
        let mut g = self.lock();
        g.episode = episode;
        g.dropped = 0;
        g.queue.retain(|m| !matches!(m, Outgoing::Frame { .. }));
        g.frames = 0;
    }

    /// Queues a frame of `episode`; when the queue is full the oldest queued frame is
    /// dropped. Returns false for a stale episode or a closed queue.
    pub fn push_frame(&self, episode: u64, text: String, produced: Instant) -> bool {
        {
            let mut g = self.lock();
            if g.closed || g.episode != episode {
                return false;
            }
            if g.frames >= self.frame_capacity {
                if let Some(i) = g
                    .queue
                    .iter()
                    .position(|m| matches!(m, Outgoing::Frame { .. }))
                {
                    g.queue.remove(i);
                    g.frames -= 1;
                    g.dropped += 1;
                    self.stats.frame_dropped();
                }
            }
            g.queue.push_back(Outgoing::Frame { text, produced });
            g.frames += 1;
        }
        self.notify.notify_one();
        true
    }

    /// Queues a control message (dropped only if the viewer has not read the last
    /// [`CONTROL_CAPACITY`] of them).
    pub fn push_control(&self, text: String) {
        {
            let mut g = self.lock();
            if g.closed || g.controls >= CONTROL_CAPACITY {
                return;
            }
            g.queue.push_back(Outgoing::Control(text));
            g.controls += 1;
        }
        self.notify.notify_one();
    }

    /// Queues a close; nothing queued after it is sent.
    pub fn push_close(&self, code: u16, reason: impl Into<String>) {
        {
            let mut g = self.lock();
            if g.closed {
                return;
            }
            g.queue.push_back(Outgoing::Close(code, reason.into()));
            g.closed = true;
        }
        self.notify.notify_one();
    }

    /// Frames dropped in the current episode.
    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }

    /// Stops the queue: the writer's next [`Outbox::pop`] returns what is left, then None.
    pub fn close(&self) {
        self.lock().closed = true;
        self.notify.notify_one();
    }

    /// The frames at the head of the queue, at most `max`, without waiting.
    pub fn take_frames(&self, max: usize) -> Vec<(String, Instant)> {
        let mut g = self.lock();
        let mut out = Vec::new();
        while out.len() < max && matches!(g.queue.front(), Some(Outgoing::Frame { .. })) {
            if let Some(Outgoing::Frame { text, produced }) = g.queue.pop_front() {
                g.frames -= 1;
                out.push((text, produced));
            }
        }
        out
    }

    /// The next message, waiting for one; None once closed and drained.
    pub async fn pop(&self) -> Option<Outgoing> {
        loop {
            {
                let mut g = self.lock();
                if let Some(m) = g.queue.pop_front() {
                    match m {
                        Outgoing::Frame { .. } => g.frames -= 1,
                        Outgoing::Control(_) => g.controls -= 1,
                        Outgoing::Close(..) => {}
                    }
                    return Some(m);
                }
                if g.closed {
                    return None;
                }
            }
            // notify_one keeps a permit when no one waits, so no wake-up is lost
            self.notify.notified().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(m: Outgoing) -> String {
        match m {
            Outgoing::Frame { text, .. } | Outgoing::Control(text) => text,
            Outgoing::Close(_, r) => r,
        }
    }

    #[tokio::test]
    async fn a_full_queue_drops_the_oldest_frame_and_keeps_control_messages() {
        let stats = Arc::new(Stats::default());
        let o = Outbox::new(2, stats.clone());
        o.begin_episode(1);
        o.push_control("start".into());
        for i in 0..5 {
            assert!(o.push_frame(1, format!("f{i}"), Instant::now()));
        }
        o.push_control("end".into());
        assert_eq!(o.dropped(), 3);
        assert_eq!(stats.snapshot().frames_dropped, 3);
        let mut seen = Vec::new();
        o.close();
        while let Some(m) = o.pop().await {
            seen.push(text(m));
        }
        assert_eq!(seen, ["start", "f3", "f4", "end"]);
    }

    #[tokio::test]
    async fn take_frames_stops_at_a_control_message_and_at_the_limit() {
        let o = Outbox::new(8, Arc::new(Stats::default()));
        o.begin_episode(1);
        for i in 0..3 {
            o.push_frame(1, format!("f{i}"), Instant::now());
        }
        o.push_control("end".into());
        o.push_frame(1, "f3".into(), Instant::now());
        let texts = |v: Vec<(String, Instant)>| v.into_iter().map(|f| f.0).collect::<Vec<_>>();
        assert_eq!(texts(o.take_frames(2)), ["f0", "f1"]);
        assert_eq!(texts(o.take_frames(8)), ["f2"]);
        assert!(o.take_frames(8).is_empty(), "the control message is next");
        assert_eq!(text(o.pop().await.unwrap()), "end");
        assert_eq!(texts(o.take_frames(8)), ["f3"]);
    }

    #[tokio::test]
    async fn frames_of_a_stale_episode_are_refused_and_purged() {
        let o = Outbox::new(8, Arc::new(Stats::default()));
        o.begin_episode(1);
        o.push_frame(1, "old".into(), Instant::now());
        o.begin_episode(2);
        assert!(!o.push_frame(1, "late".into(), Instant::now()));
        assert!(o.push_frame(2, "new".into(), Instant::now()));
        o.close();
        assert_eq!(text(o.pop().await.unwrap()), "new");
        assert!(o.pop().await.is_none());
    }
}
