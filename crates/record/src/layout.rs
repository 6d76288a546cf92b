//! Where things live in a recording: entity paths, timelines, and the blueprint the
//! viewer opens with.

use astrodog_sim::Robot;
use re_sdk::blueprint::components::PanelState;
use re_sdk::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial3DView, Tabs,
    TextDocumentView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use re_sdk::{EntityPath, EntityPathPart};

/// The timeline of simulated time (a duration, seconds from the episode's start).
pub const SIM_TIME: &str = "sim_time";
/// The sequence of control steps (0 is the initial state).
pub const STEP: &str = "step";
/// The application id recordings are filed under in the viewer.
pub const APPLICATION_ID: &str = "astrodog";

/// Root of the robot's entity tree; the URDF's root link hangs below it.
pub const ROBOT: &str = "robot";
/// Attitude series: `/attitude/{roll,pitch,yaw}/{actual,target}` (deg).
pub const ATTITUDE: &str = "attitude";
/// Joint series: `/joints/{angle,velocity,torque,target}/<URDF joint name>`.
pub const JOINTS: &str = "joints";
/// Reward terms: `/reward/<term>`.
pub const REWARD: &str = "reward";

/// Root of the landing metrics' series: work done so far (J), joint speed rms (rad/s).
pub const LANDING: &str = "landing";
/// Self-collision summary: `/self_collision/pairs` (count) and `/self_collision/events`
/// (text log of contacts starting and ending).
pub const SELF_COLLISION: &str = "self_collision";

/// Root of a grounded scenario's series: `/ground/force_n` (the ground's normal force,
/// N), `/ground/contacts` (links touching it), `/ground/phase` (a text log of the
/// phases: flight, landing, rest, ...) and `/ground/touchdown` (the touchdown summary,
/// a text document at the episode's end).
pub const GROUND: &str = "ground";
/// The ground itself, in the 3D view: `/robot/ground_plane` (a slab and a grid on it,
/// logged once, static).
pub const GROUND_PLANE: &str = "ground_plane";
/// Child of the ground plane's entity holding a rough ground's rocks (ellipsoids in the
/// plane's frame, their upper halves above it; static).
pub const ROCKS: &str = "rocks";
/// Child of the ground plane's entity holding the opaque bed under the rocks that hides
/// their lower halves (static).
pub const ROCK_BED: &str = "rock_bed";
/// Child of a link's entity holding the marker shown while it touches the ground.
pub const GROUND_MARKER: &str = "ground_contact";

/// The three attitude axes, in [`astrodog_sim::Frame::euler_deg`] order.
pub const AXES: [&str; 3] = ["roll", "pitch", "yaw"];
/// The per-joint quantities and their units.
pub const JOINT_SERIES: [(&str, &str); 4] = [
    ("angle", "rad"),
    ("velocity", "rad/s"),
    ("torque", "N m"),
    ("target", "rad"),
];

/// Child of a link's entity holding its visual primitives.
pub const VISUAL: &str = "visual";
/// Child of a link's entity holding its collision primitives (wireframe).
pub const COLLISION: &str = "collision";
/// Child of a link's entity holding the marker shown while it is in self-collision.
pub const MARKER: &str = "self_collision";

/// An entity path from plain names (each name is one part, never split at `/`).
pub fn path<S: AsRef<str>>(parts: impl IntoIterator<Item = S>) -> EntityPath {
    EntityPath::new(
        parts
            .into_iter()
            .map(|p| EntityPathPart::new(p.as_ref()))
            .collect(),
    )
}

/// The entity path of every link, in [`Robot::links`] order: the URDF's link tree under
/// `/robot`, e.g. `/robot/trunk/FL_hip/FL_thigh/FL_calf/FL_foot`.
pub fn link_paths(robot: &Robot) -> Vec<EntityPath> {
    let mut out: Vec<EntityPath> = Vec::with_capacity(robot.links.len());
    for link in &robot.links {
        // links are in topological order, so a parent's path is already known
        let parent = link
            .parent
            .and_then(|p| out.get(p).cloned())
            .unwrap_or_else(|| path([ROBOT]));
        out.push(parent.join(&path([link.name.as_str()])));
    }
    out
}

/// The blueprint: the 3D view of the robot beside roll, pitch and yaw (each with its
/// target), above tabs of joint angles, speeds, torques and targets, reward terms and
/// self-collisions, and with a ground (`grounded`) its force and contacts, the phases'
/// log and the touchdown summary; the time panel on `sim_time`, the blueprint and
/// selection panels collapsed.
pub fn blueprint(grounded: bool) -> Blueprint {
    let series = |name: String, origin: EntityPath| -> ContainerLike {
        TimeSeriesView::new(name).with_origin(origin).into()
    };
    let attitude: Vec<ContainerLike> = AXES
        .iter()
        .map(|a| series(format!("{a} (deg)"), path([ATTITUDE, a])))
        .collect();
    let mut tabs: Vec<ContainerLike> = JOINT_SERIES
        .iter()
        .map(|(q, unit)| series(format!("joint {q} ({unit})"), path([JOINTS, q])))
        .collect();
    tabs.push(series("reward".into(), path([REWARD])));
    tabs.push(series("self-collision".into(), path([SELF_COLLISION])));
    if grounded {
        tabs.push(series("ground".into(), path([GROUND])));
        tabs.push(
            TextLogView::new("phase")
                .with_origin(path([GROUND, "phase"]))
                .into(),
        );
        tabs.push(
            TextDocumentView::new("touchdown")
                .with_origin(path([GROUND, "touchdown"]))
                .into(),
        );
    }
    let mut right = attitude;
    right.push(Tabs::new(tabs).into());
    let root = Horizontal::new([
        Spatial3DView::new("robot")
            .with_origin(path([ROBOT]))
            .into(),
        Vertical::new(right)
            .with_row_shares([1.0, 1.0, 1.0, 1.5])
            .into(),
    ])
    .with_column_shares([1.3, 1.0]);
    // the side panels start collapsed, leaving the width to the views
    Blueprint::new(root)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_timeline(SIM_TIME))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_paths_follow_the_urdf_tree() {
        let robot = Robot::a1();
        let paths = link_paths(&robot);
        assert_eq!(paths.len(), robot.links.len());
        for (k, link) in robot.links.iter().enumerate() {
            // every link's path is its parent's path plus its own name
            let parent = match link.parent {
                Some(p) => paths[p].clone(),
                None => path([ROBOT]),
            };
            assert_eq!(paths[k], parent.join(&path([link.name.as_str()])));
        }
        let foot = robot.link_index("FL_foot").expect("A1 has FL_foot");
        assert_eq!(
            paths[foot].to_string(),
            "/robot/trunk/FL_hip/FL_thigh/FL_calf/FL_foot"
        );
    }

    #[test]
    fn a_name_with_a_slash_stays_one_part() {
        assert_eq!(path(["a/b"]).len(), 1);
    }
}
