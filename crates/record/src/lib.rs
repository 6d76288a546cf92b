//! astrodog-record: Rerun recordings of maneuvers.
//!
//! [`Recorder`] is a [`astrodog_env::FrameSink`]: the one runner
//! ([`astrodog_env::run_episode`]) hands it the same frames it hands every other sink,
//! and it logs them to an `.rrd` file or streams them to a live viewer. It never
//! simulates anything itself.
//!
//! What a recording holds, on the `sim_time` timeline and the `step` sequence (see
//! [`layout`] for the exact entity paths):
//! - the robot's links as their URDF visual and collision primitives under an entity
//!   tree that follows the URDF's link tree (`/robot/trunk/FL_hip/FL_thigh/...`), each
//!   link's transform relative to its parent per frame;
//! - roll, pitch and yaw and their targets; joint angles, speeds, torques and targets;
//!   reward terms;
//! - self-collision markers on the colliding links, a count of pairs in contact and a
//!   text log of contacts starting and ending;
//! - in a scenario with a ground: the ground (a slab with a grid, tilted by its
//!   normal, static), a marker on each link touching it, its normal force and the
//!   number of links on it as series, a text log of the phases, and the touchdown
//!   summary as a text document at the end and as a recording property;
//! - the scenario, controller and their files as recording properties, the episode's
//!   summary as another, and a blueprint with the 3D view beside the attitude plots.
//!
//! [`LoadedRecording`] reads a file back with Rerun's own loader.
//!
//! The rerun SDK is built without default features: no viewer compiled in and no
//! analytics.

#![warn(missing_docs)]

mod error;
pub mod layout;
mod reader;
mod recorder;

pub use error::{RecordError, Result};
pub use reader::{Ellipsoid, LoadedRecording};
pub use recorder::{viewer_url, Output, Recorder, RecordingMeta, RecordingStats};

/// The version of the Rerun SDK recordings are written with (`0.36.3`); open them with
/// the viewer of the same version.
pub fn rerun_version() -> String {
    re_sdk::build_info().version.to_string()
}
