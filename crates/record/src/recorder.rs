//! The recording sink: the runner's frames, logged to an `.rrd` file or a live viewer.

use std::collections::{BTreeMap, BTreeSet};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::time::Duration;

use astrodog_env::{EpisodeSummary, FrameSink, StepRecord, TouchdownSummary};
use astrodog_sim::{
    Geometry, Ground, GroundContact, Robot, Rock, Scenario, Shape, Sim, SimError, JOINT_NAMES,
    NUM_JOINTS,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use re_sdk::{AsComponents, EntityPath, RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{
    Boxes3D, Clear, Cylinders3D, Ellipsoids3D, LineStrips3D, Points3D, Scalars, SeriesLines,
    TextDocument, TextLog, Transform3D, ViewCoordinates,
};
use re_sdk_types::components::{Color, FillMode, Text};
use re_sdk_types::AnyValues;

use re_sdk::external::re_uri::RedapUri;

use crate::error::{one_line, RecordError, Result};
use crate::layout::{self, path};

/// Where a recording goes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Output {
    /// An `.rrd` file, written beside the target under a temporary name and moved into
    /// place by [`Recorder::finish`].
    File(PathBuf),
    /// A viewer spawned from the `rerun` executable on PATH, streamed to live.
    Spawn,
    /// A running viewer's gRPC proxy, streamed to live: `HOST:PORT` or a full
    /// `rerun+http://HOST:PORT/proxy` URL.
    Connect(String),
}

/// What the recording says about itself (its recording properties).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordingMeta {
    /// The scenario file as given.
    pub scenario_path: String,
    /// What drives the joints, as the controller describes itself.
    pub controller: String,
    /// The policy or script file, if any.
    pub controller_path: Option<String>,
    /// The robot description file.
    pub urdf: String,
}

/// How long a live viewer gets to take the data before the recording fails.
const VIEWER_TIMEOUT: Duration = Duration::from_secs(30);
/// How long to wait for a viewer's port to accept a connection.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

type Rgb = [u8; 3];
const TRUNK_COLOR: Rgb = [70, 90, 120];
const LEG_COLOR: Rgb = [185, 190, 198];
const FOOT_COLOR: Rgb = [40, 40, 40];
const COLLISION_COLOR: Rgb = [255, 200, 40];
const MARKER_COLOR: Rgb = [230, 30, 30];
const AXIS_COLORS: [Rgb; 3] = [[214, 39, 40], [44, 160, 44], [31, 119, 180]];
const TARGET_COLOR: Rgb = [120, 120, 120];
const GROUND_COLOR: [u8; 4] = [150, 135, 115, 110];
const GROUND_GRID_COLOR: Rgb = [105, 95, 85];
const CONTACT_COLOR: Rgb = [40, 200, 90];
/// Half the side of the square of ground drawn (m), and the spacing of its grid.
const GROUND_HALF_SIDE_M: f32 = 5.0;
const GROUND_GRID_M: f32 = 0.5;
/// Thickness of the slab drawn below the ground's surface (m).
const GROUND_SLAB_M: f32 = 0.01;
/// A rough ground's rocks, and the opaque bed under the slab that hides their lower halves.
const ROCK_COLOR: Rgb = [125, 114, 100];
const ROCK_BED_COLOR: Rgb = [112, 101, 87];

fn color([r, g, b]: Rgb) -> Color {
    Color::from_rgb(r, g, b)
}

enum Destination {
    File { path: PathBuf, tmp: PathBuf },
    Live { addr: String },
}

impl Destination {
    fn label(&self) -> String {
        match self {
            Self::File { path, .. } => path.display().to_string(),
            Self::Live { addr } => addr.clone(),
        }
    }
}

/// A [`FrameSink`] that logs every frame the runner hands it to a Rerun recording.
///
/// On creation it logs the robot's shapes, the series styles, the recording properties
/// and the blueprint; per frame, on the `sim_time` timeline and the `step` sequence, the
/// link transforms, attitude and its target, joint angles, speeds, torques and targets,
/// reward terms and self-collision markers, and with a ground its plane (once), a rough
/// ground's rocks (once, at the first frame, from the simulator), contact markers,
/// force, phase and, at the end, the touchdown summary. It never simulates anything
/// itself.
pub struct Recorder {
    rec: RecordingStream,
    dest: Destination,
    links: Vec<EntityPath>,
    link_names: Vec<String>,
    marker_at: Vec<[f32; 3]>,
    target_deg: [f64; 3],
    /// Control step (s), and the drive's work so far (J).
    dt: f64,
    work_j: f64,
    marked: BTreeSet<usize>,
    touching: BTreeSet<[usize; 2]>,
    /// Links marked as on the ground, and the last phase logged.
    on_ground: BTreeSet<usize>,
    phase: Option<&'static str>,
    styled_terms: BTreeSet<String>,
    /// The ground plane's entity frame (its origin under the start, its z axis the
    /// normal), with a ground; whether its rocks are logged.
    plane: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
    rocks_logged: bool,
    frames: usize,
    finished: bool,
}

/// What [`Recorder::finish`] reports.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordingStats {
    /// Frames logged.
    pub frames: usize,
    /// Where the recording went: the file, or the viewer's address.
    pub destination: String,
}

fn log_err(what: &EntityPath, e: impl std::fmt::Display) -> RecordError {
    RecordError::Log {
        what: what.to_string(),
        reason: one_line(e),
    }
}

/// The gRPC proxy URL of a viewer address given as `HOST:PORT` or as a URL.
pub fn viewer_url(addr: &str) -> Result<String> {
    let bad = |reason: &str| RecordError::BadAddress {
        addr: addr.to_string(),
        reason: reason.to_string(),
    };
    let addr = addr.trim();
    if addr.is_empty() {
        return Err(bad("empty"));
    }
    let url = if addr.contains("://") {
        addr.to_string()
    } else {
        let (host, port) = addr
            .rsplit_once(':')
            .ok_or_else(|| bad("expected HOST:PORT or rerun+http://HOST:PORT/proxy"))?;
        if host.is_empty() {
            return Err(bad("no host"));
        }
        port.parse::<u16>()
            .map_err(|_| bad("the port is not a number from 0 to 65535"))?;
        format!("rerun+http://{addr}/proxy")
    };
    match url.parse::<RedapUri>() {
        Ok(RedapUri::Proxy(_)) => Ok(url),
        Ok(_) => Err(bad("not a viewer's proxy endpoint (…/proxy)")),
        Err(e) => Err(bad(&one_line(e))),
    }
}

/// Fails fast when nothing listens at a viewer's URL: the SDK would otherwise keep
/// retrying in the background and block when the stream is dropped.
fn check_listening(url: &str) -> Result<()> {
    let fail = |reason: String| RecordError::Viewer {
        addr: url.to_string(),
        reason,
    };
    let Ok(RedapUri::Proxy(uri)) = url.parse::<RedapUri>() else {
        return Err(fail("not a proxy endpoint".into()));
    };
    let hostport = format!("{}:{}", uri.origin.format_host(), uri.origin.port);
    let addrs: Vec<SocketAddr> = hostport
        .to_socket_addrs()
        .map_err(|e| fail(format!("cannot resolve {hostport}: {}", one_line(e))))?
        .collect();
    let mut last = format!("{hostport} resolves to no address");
    for a in addrs {
        match TcpStream::connect_timeout(&a, CONNECT_TIMEOUT) {
            Ok(_) => return Ok(()),
            Err(e) => last = format!("nothing listening at {a}: {}", one_line(e)),
        }
    }
    Err(fail(last))
}

/// The temporary name a file recording is written under until it is complete.
fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_owned()).unwrap_or_default();
    name.push(".partial");
    path.with_file_name(name)
}

fn check_output_file(path: &Path) -> Result<PathBuf> {
    let bad = |reason: &str| RecordError::BadOutput {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    if path.file_name().is_none() || path.as_os_str().to_string_lossy().ends_with('/') {
        return Err(bad("not a file name"));
    }
    if path.is_dir() {
        return Err(bad("is a directory"));
    }
    let tmp = partial_path(path);
    // create it here, so that an unwritable place is reported with its own I/O error
    std::fs::File::create(&tmp).map_err(|source| RecordError::Create {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(tmp)
}

fn quat_of(p: &[f64; 7]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6]))
}

/// A rotation as Rerun's quaternion (f32, xyzw).
fn rerun_quaternion(r: &UnitQuaternion<f64>) -> re_sdk_types::datatypes::Quaternion {
    let q = r.quaternion();
    re_sdk_types::datatypes::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
}

/// The ground plane's entity frame: its origin the point of the plane under the start,
/// its z axis the plane's normal.
fn plane_frame(g: &Ground, start: [f64; 3]) -> (Vector3<f64>, UnitQuaternion<f64>) {
    // the normal points up (checked with the scenario), so never opposite to z
    let r = UnitQuaternion::rotation_between(&Vector3::z(), &g.unit_normal())
        .unwrap_or_else(UnitQuaternion::identity);
    (g.foot_of(&Vector3::from(start)), r)
}

fn to_rerun(t: &Vector3<f64>, r: &UnitQuaternion<f64>) -> Transform3D {
    Transform3D::from_translation_rotation(
        [t.x as f32, t.y as f32, t.z as f32],
        rerun_quaternion(r),
    )
}

/// The pose of `child` in `parent`'s frame, both given as world `[x, y, z, qw, qx, qy, qz]`.
fn relative(parent: &[f64; 7], child: &[f64; 7]) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let (pr, cr) = (quat_of(parent), quat_of(child));
    let d = Vector3::new(
        child[0] - parent[0],
        child[1] - parent[1],
        child[2] - parent[2],
    );
    (pr.inverse() * d, pr.inverse() * cr)
}

/// The primitives of one link's geometry list, grouped by kind, in the link's frame.
fn shapes(geoms: &[Geometry], rgb: Rgb, wire: bool) -> Vec<Box<dyn AsComponents>> {
    let mut boxes = (Vec::new(), Vec::new(), Vec::new());
    let mut cyl = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut sph = (Vec::new(), Vec::new(), Vec::new());
    for g in geoms {
        let t = g.origin.translation;
        let c = [t.x as f32, t.y as f32, t.z as f32];
        let q = rerun_quaternion(&g.origin.rotation);
        match g.shape {
            Shape::Box { size } => {
                boxes.0.push(size.map(|s| s as f32 * 0.5));
                boxes.1.push(c);
                boxes.2.push(q);
            }
            Shape::Cylinder { radius, length } => {
                cyl.0.push(length as f32);
                cyl.1.push(radius as f32);
                cyl.2.push(c);
                cyl.3.push(q);
            }
            Shape::Sphere { radius } => {
                sph.0.push(radius as f32);
                sph.1.push(c);
                sph.2.push(q);
            }
        }
    }
    let fill = if wire {
        FillMode::MajorWireframe
    } else {
        FillMode::Solid
    };
    let color = color(rgb);
    let mut out: Vec<Box<dyn AsComponents>> = Vec::new();
    if !boxes.0.is_empty() {
        out.push(Box::new(
            Boxes3D::from_centers_and_half_sizes(boxes.1, boxes.0)
                .with_quaternions(boxes.2)
                .with_colors([color])
                .with_fill_mode(fill),
        ));
    }
    if !cyl.0.is_empty() {
        out.push(Box::new(
            Cylinders3D::from_lengths_and_radii(cyl.0, cyl.1)
                .with_centers(cyl.2)
                .with_quaternions(cyl.3)
                .with_colors([color])
                .with_fill_mode(fill),
        ));
    }
    if !sph.0.is_empty() {
        out.push(Box::new(
            Ellipsoids3D::from_centers_and_radii(sph.1, sph.0)
                .with_quaternions(sph.2)
                .with_colors([color])
                .with_fill_mode(fill),
        ));
    }
    out
}

impl Recorder {
    /// Opens the output and logs everything that does not change over the episode: the
    /// robot's shapes under its link tree, series styles, the recording properties
    /// (scenario, controller and their files) and the blueprint.
    ///
    /// A file that cannot be created, an address that is not one, or a viewer that cannot
    /// be spawned is an error here, before the episode runs.
    pub fn create(
        output: &Output,
        robot: &Robot,
        scenario: &Scenario,
        meta: &RecordingMeta,
    ) -> Result<Self> {
        let name = format!("{} · {}", scenario.name, meta.controller);
        let builder = RecordingStreamBuilder::new(layout::APPLICATION_ID)
            .recording_name(name)
            .with_blueprint(layout::blueprint(scenario.ground.is_some()));
        let (rec, dest) = match output {
            Output::File(p) => {
                let tmp = check_output_file(p)?;
                let rec = builder.save(&tmp).map_err(|e| RecordError::Finish {
                    path: p.clone(),
                    reason: one_line(e),
                })?;
                (
                    rec,
                    Destination::File {
                        path: p.clone(),
                        tmp,
                    },
                )
            }
            Output::Spawn => {
                let opts = re_sdk::SpawnOptions::default();
                let addr = opts.connect_addr().to_string();
                let rec = builder
                    .spawn_opts(&opts)
                    .map_err(|e| RecordError::Spawn(one_line(e)))?;
                (rec, Destination::Live { addr })
            }
            Output::Connect(addr) => {
                let url = viewer_url(addr)?;
                check_listening(&url)?;
                let rec = builder.connect_grpc_opts(url.clone()).map_err(|e| {
                    RecordError::BadAddress {
                        addr: addr.clone(),
                        reason: one_line(e),
                    }
                })?;
                (rec, Destination::Live { addr: url })
            }
        };
        let links = layout::link_paths(robot);
        let marker_at = robot
            .links
            .iter()
            .map(|l| {
                l.collision
                    .first()
                    .or_else(|| l.visual.first())
                    .map(|g| {
                        let t = g.origin.translation;
                        [t.x as f32, t.y as f32, t.z as f32]
                    })
                    .unwrap_or([0.0; 3])
            })
            .collect();
        let mut me = Self {
            rec,
            dest,
            links,
            link_names: robot.link_names(),
            marker_at,
            target_deg: scenario.target.attitude_deg,
            dt: 1.0 / scenario.control_hz,
            work_j: 0.0,
            marked: BTreeSet::new(),
            touching: BTreeSet::new(),
            on_ground: BTreeSet::new(),
            phase: None,
            styled_terms: BTreeSet::new(),
            plane: scenario
                .ground
                .as_ref()
                .map(|g| plane_frame(g, scenario.initial.base_pos_m)),
            rocks_logged: false,
            frames: 0,
            finished: false,
        };
        me.log_static_content(robot, scenario, meta)?;
        if let Destination::Live { addr } = &me.dest {
            // a viewer that is not there shows up here rather than after the episode
            me.rec
                .flush_with_timeout(VIEWER_TIMEOUT)
                .map_err(|e| RecordError::Viewer {
                    addr: addr.clone(),
                    reason: one_line(e),
                })?;
        }
        Ok(me)
    }

    fn log(&self, path: &EntityPath, what: &impl AsComponents) -> Result<()> {
        self.rec
            .log(path.clone(), what)
            .map_err(|e| log_err(path, e))
    }

    fn log_static(&self, path: &EntityPath, what: &dyn AsComponents) -> Result<()> {
        self.rec
            .log_static(path.clone(), what)
            .map_err(|e| log_err(path, e))
    }

    fn log_static_content(
        &mut self,
        robot: &Robot,
        scenario: &Scenario,
        meta: &RecordingMeta,
    ) -> Result<()> {
        self.log_static(&path([layout::ROBOT]), &ViewCoordinates::RIGHT_HAND_Z_UP())?;
        for (k, link) in robot.links.iter().enumerate() {
            let rgb = if link.parent.is_none() {
                TRUNK_COLOR
            } else if link.parent_joint.as_ref().is_some_and(|j| j.axis.is_none()) {
                FOOT_COLOR
            } else {
                LEG_COLOR
            };
            let base = self.links[k].clone();
            for s in shapes(&link.visual, rgb, false) {
                self.log_static(&base.join(&path([layout::VISUAL])), s.as_ref())?;
            }
            for s in shapes(&link.collision, COLLISION_COLOR, true) {
                self.log_static(&base.join(&path([layout::COLLISION])), s.as_ref())?;
            }
        }
        for (k, axis) in layout::AXES.iter().enumerate() {
            let p = path([layout::ATTITUDE, axis]);
            self.log_static(
                &p.join(&path(["actual"])),
                &SeriesLines::new()
                    .with_names([*axis])
                    .with_colors([color(AXIS_COLORS[k])])
                    .with_widths([2.0]),
            )?;
            self.log_static(
                &p.join(&path(["target"])),
                &SeriesLines::new()
                    .with_names([format!("{axis} target")])
                    .with_colors([color(TARGET_COLOR)])
                    .with_widths([1.0]),
            )?;
        }
        for (q, _) in layout::JOINT_SERIES {
            for joint in JOINT_NAMES {
                self.log_static(
                    &path([layout::JOINTS, q, joint]),
                    &SeriesLines::new().with_names([joint]),
                )?;
            }
        }
        self.log_static(
            &path([layout::SELF_COLLISION, "pairs"]),
            &SeriesLines::new()
                .with_names(["link pairs in contact"])
                .with_colors([color(MARKER_COLOR)]),
        )?;
        if let Some(g) = &scenario.ground {
            self.log_ground_plane(g, scenario.initial.base_pos_m)?;
            for (name, label) in [
                ("force_n", "ground force (N)"),
                ("contacts", "links on the ground"),
            ] {
                self.log_static(
                    &path([layout::GROUND, name]),
                    &SeriesLines::new().with_names([label]),
                )?;
            }
        }
        let s = scenario;
        let mut props = AnyValues::default()
            .with_component::<Text>("scenario_file", [meta.scenario_path.as_str()])
            .with_component::<Text>("scenario", [s.name.as_str()])
            .with_component::<Text>("controller", [meta.controller.as_str()])
            .with_component::<Text>("urdf", [meta.urdf.as_str()])
            .with_component::<Text>("duration_s", [s.duration_s.to_string()])
            .with_component::<Text>("control_hz", [s.control_hz.to_string()])
            .with_component::<Text>("initial_attitude_deg", [fmt3(s.initial.attitude_deg)])
            .with_component::<Text>("target_attitude_deg", [fmt3(s.target.attitude_deg)]);
        if let Some(file) = &meta.controller_path {
            props = props.with_component::<Text>("controller_file", [file.as_str()]);
        }
        // the perturbation in force, every field as the scenario's [perturb] spells it
        let perturb = serde_json::to_string(&s.perturb).unwrap_or_default();
        props = props.with_component::<Text>("perturb", [perturb]);
        let p = EntityPath::properties().join(&path(["astrodog"]));
        self.rec
            .send_property("astrodog", &props)
            .map_err(|e| log_err(&p, e))
    }

    /// The ground under the robot's start, static: a square slab whose top face is the
    /// plane, tilted by its normal, with a grid on it.
    fn log_ground_plane(&self, g: &Ground, start: [f64; 3]) -> Result<()> {
        let (centre, r) = plane_frame(g, start);
        let base = path([layout::ROBOT, layout::GROUND_PLANE]);
        self.log_static(&base, &to_rerun(&centre, &r))?;
        let [cr, cg, cb, ca] = GROUND_COLOR;
        let h = GROUND_HALF_SIDE_M;
        let t = 0.5 * GROUND_SLAB_M;
        self.log_static(
            &base,
            &Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, -t]], [[h, h, t]])
                .with_colors([Color::from_unmultiplied_rgba(cr, cg, cb, ca)])
                .with_fill_mode(FillMode::Solid),
        )?;
        let k = (h / GROUND_GRID_M).round() as i32;
        let lines: Vec<[[f32; 3]; 2]> = (-k..=k)
            .flat_map(|i| {
                let x = i as f32 * GROUND_GRID_M;
                [[[x, -h, 0.0], [x, h, 0.0]], [[-h, x, 0.0], [h, x, 0.0]]]
            })
            .collect();
        self.log_static(
            &base.join(&path(["grid"])),
            &LineStrips3D::new(lines)
                .with_colors([color(GROUND_GRID_COLOR)])
                .with_radii([0.002]),
        )
    }

    /// Logs a rough ground's rocks, static, under the ground plane's entity (whose z axis
    /// is the plane's normal): `/robot/ground_plane/rocks`, an ellipsoid per rock of
    /// half-sizes (radius, radius, height) centred on the plane, the upper half standing
    /// on it, and `/robot/ground_plane/rock_bed`, an opaque slab under the ground's that
    /// hides their lower halves. [`FrameSink::frame`] logs the simulator's rocks at the
    /// first frame; a recording of frames from elsewhere is handed those of a simulator
    /// built from the scenario (`Scenario::build_sim`). Nothing without a ground or
    /// rocks, and nothing the second time.
    pub fn log_rocks(&mut self, rocks: &[Rock]) -> Result<()> {
        let Some((origin, r)) = self.plane else {
            return Ok(());
        };
        if self.rocks_logged || rocks.is_empty() {
            return Ok(());
        }
        self.rocks_logged = true;
        let to_plane = r.inverse();
        let mut centres = Vec::with_capacity(rocks.len());
        let mut half_sizes = Vec::with_capacity(rocks.len());
        let (mut lo, mut hi, mut depth) = ([f32::MAX; 2], [f32::MIN; 2], 0.0f32);
        for rock in rocks {
            let c = to_plane * (Vector3::from(rock.centre) - origin);
            let c = [c.x as f32, c.y as f32, c.z as f32];
            let (radius, height) = (rock.radius_m as f32, rock.height_m as f32);
            for k in 0..2 {
                lo[k] = lo[k].min(c[k] - radius);
                hi[k] = hi[k].max(c[k] + radius);
            }
            depth = depth.max(height);
            centres.push(c);
            half_sizes.push([radius, radius, height]);
        }
        let base = path([layout::ROBOT, layout::GROUND_PLANE]);
        self.log_static(
            &base.join(&path([layout::ROCKS])),
            &Ellipsoids3D::from_centers_and_half_sizes(centres, half_sizes)
                .with_colors([color(ROCK_COLOR)])
                .with_fill_mode(FillMode::Solid),
        )?;
        // under the rock field, just below the ground's translucent slab
        let t = 0.5 * depth;
        self.log_static(
            &base.join(&path([layout::ROCK_BED])),
            &Boxes3D::from_centers_and_half_sizes(
                [[
                    0.5 * (lo[0] + hi[0]),
                    0.5 * (lo[1] + hi[1]),
                    -GROUND_SLAB_M - t,
                ]],
                [[0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), t]],
            )
            .with_colors([color(ROCK_BED_COLOR)])
            .with_fill_mode(FillMode::Solid),
        )
    }

    /// Logs the next frame of a robot's episode: what [`FrameSink::frame`] does for
    /// frames of astrodog's simulator, for frames from elsewhere (a trajectory file).
    pub fn log_frame(&mut self, robot: &Robot, rec: &StepRecord<'_>) -> Result<()> {
        let f = rec.frame;
        let n = robot.links.len();
        if f.link_poses.len() != n || self.links.len() != n {
            return Err(RecordError::Log {
                what: format!("frame at t = {} s", f.t),
                reason: format!("{} link poses for a robot of {n} links", f.link_poses.len()),
            });
        }
        self.rec.set_time_sequence(layout::STEP, self.frames as i64);
        self.rec.set_duration_secs(layout::SIM_TIME, f.t);
        for (k, link) in robot.links.iter().enumerate() {
            let (t, r) = match link.parent {
                Some(p) if p < n => relative(&f.link_poses[p], &f.link_poses[k]),
                _ => {
                    let w = &f.link_poses[k];
                    (Vector3::new(w[0], w[1], w[2]), quat_of(w))
                }
            };
            self.log(&self.links[k], &to_rerun(&t, &r))?;
        }
        for (k, axis) in layout::AXES.iter().enumerate() {
            let p = path([layout::ATTITUDE, axis]);
            self.log(&p.join(&path(["actual"])), &Scalars::single(f.euler_deg[k]))?;
            self.log(
                &p.join(&path(["target"])),
                &Scalars::single(self.target_deg[k]),
            )?;
        }
        let series: [(&str, &[f64; NUM_JOINTS]); 4] = [
            ("angle", &f.q),
            ("velocity", &f.qd),
            ("torque", &f.tau),
            ("target", &f.targets),
        ];
        for (q, values) in series {
            for (joint, v) in JOINT_NAMES.iter().zip(values.iter()) {
                self.log(&path([layout::JOINTS, q, joint]), &Scalars::single(*v))?;
            }
        }
        for (term, v) in rec.reward {
            let p = path([layout::REWARD, term.as_str()]);
            if self.styled_terms.insert(term.clone()) {
                self.log_static(&p, &SeriesLines::new().with_names([term.as_str()]))?;
            }
            self.log(&p, &Scalars::single(*v))?;
        }
        if self.frames > 0 {
            let power: f64 = f.tau.iter().zip(&f.qd).map(|(t, v)| (t * v).abs()).sum();
            self.work_j += power * self.dt;
        }
        let speed_rms = (f.qd.iter().map(|v| v * v).sum::<f64>() / f.qd.len() as f64).sqrt();
        for (name, v) in [("work_j", self.work_j), ("joint_speed_rms", speed_rms)] {
            let p = path([layout::LANDING, name]);
            if self.frames == 0 {
                self.log_static(&p, &SeriesLines::new().with_names([name]))?;
            }
            self.log(&p, &Scalars::single(v))?;
        }
        self.log_self_collisions(f)?;
        if let Some(g) = &f.ground {
            self.log_ground(g)?;
        }
        self.frames += 1;
        Ok(())
    }

    fn name(&self, link: usize) -> &str {
        self.link_names.get(link).map_or("?", String::as_str)
    }

    fn log_self_collisions(&mut self, f: &astrodog_sim::Frame) -> Result<()> {
        let mut now: BTreeMap<usize, Vec<String>> = BTreeMap::new();
        let mut pairs = BTreeSet::new();
        let mut events = Vec::new();
        for c in &f.self_collisions {
            let [a, b] = c.links;
            if a >= self.links.len() || b >= self.links.len() {
                continue;
            }
            let mm = c.depth_m * 1e3;
            now.entry(a)
                .or_default()
                .push(format!("touches {} ({mm:.1} mm)", self.name(b)));
            now.entry(b)
                .or_default()
                .push(format!("touches {} ({mm:.1} mm)", self.name(a)));
            if pairs.insert([a, b]) && !self.touching.contains(&[a, b]) {
                events.push((
                    format!(
                        "{} touches {} ({mm:.1} mm deep)",
                        self.name(a),
                        self.name(b)
                    ),
                    "WARN",
                ));
            }
        }
        for [a, b] in self.touching.difference(&pairs) {
            events.push((
                format!("{} and {} apart", self.name(*a), self.name(*b)),
                "INFO",
            ));
        }
        let now: BTreeMap<usize, String> =
            now.into_iter().map(|(l, v)| (l, v.join(", "))).collect();
        self.marked = self.mark(layout::MARKER, &now, &self.marked, MARKER_COLOR, 0.03)?;
        let ev = path([layout::SELF_COLLISION, "events"]);
        for (text, level) in events {
            self.log(&ev, &TextLog::new(text).with_level(level))?;
        }
        self.log(
            &path([layout::SELF_COLLISION, "pairs"]),
            &Scalars::single(pairs.len() as f64),
        )?;
        self.touching = pairs;
        Ok(())
    }

    /// Shows a marker (the entity `child` of each link's) on every link of `now`, with
    /// its label, and clears those of `shown` no longer in it; returns the links marked.
    fn mark(
        &self,
        child: &str,
        now: &BTreeMap<usize, String>,
        shown: &BTreeSet<usize>,
        rgb: Rgb,
        radius: f32,
    ) -> Result<BTreeSet<usize>> {
        for (link, label) in now {
            self.log(
                &self.links[*link].join(&path([child])),
                &Points3D::new([self.marker_at[*link]])
                    .with_radii([radius])
                    .with_colors([color(rgb)])
                    .with_labels([label.as_str()]),
            )?;
        }
        for link in shown.iter().filter(|l| !now.contains_key(l)) {
            self.log(&self.links[*link].join(&path([child])), &Clear::flat())?;
        }
        Ok(now.keys().copied().collect())
    }

    /// The ground's normal force and the links on it as series, a marker on each of
    /// those links, and a line of the phase log whenever the phase changes.
    fn log_ground(&mut self, g: &GroundContact) -> Result<()> {
        self.log(
            &path([layout::GROUND, "force_n"]),
            &Scalars::single(g.force_n),
        )?;
        self.log(
            &path([layout::GROUND, "contacts"]),
            &Scalars::single(g.links.len() as f64),
        )?;
        let phase = g.phase.name();
        if self.phase != Some(phase) {
            let on: Vec<&str> = g.links.iter().map(|l| self.name(*l)).collect();
            let text = if on.is_empty() {
                phase.to_string()
            } else {
                format!(
                    "{phase}: {} on the ground, {:.2} N",
                    on.join(", "),
                    g.force_n
                )
            };
            self.log(
                &path([layout::GROUND, "phase"]),
                &TextLog::new(text).with_level("INFO"),
            )?;
            self.phase = Some(phase);
        }
        let now: BTreeMap<usize, String> = g
            .links
            .iter()
            .filter(|l| **l < self.links.len())
            .map(|l| (*l, "on the ground".to_string()))
            .collect();
        self.on_ground = self.mark(
            layout::GROUND_MARKER,
            &now,
            &self.on_ground,
            CONTACT_COLOR,
            0.025,
        )?;
        Ok(())
    }

    /// Logs the episode's summary as a recording property, waits until everything has
    /// reached the file or the viewer, and (for a file) moves it into place.
    pub fn finish(mut self, summary: &EpisodeSummary) -> Result<RecordingStats> {
        let fail = |reason: String| match &self.dest {
            Destination::File { path, .. } => RecordError::Finish {
                path: path.clone(),
                reason,
            },
            Destination::Live { addr } => RecordError::Viewer {
                addr: addr.clone(),
                reason,
            },
        };
        let e = summary.final_error_deg;
        let m = summary.max_error_deg;
        let props = AnyValues::default()
            .with_component::<Text>("steps", [summary.steps.to_string()])
            .with_component::<Text>("final_error_deg", [fmt3(e)])
            .with_component::<Text>("max_error_deg", [fmt3(m)])
            .with_component::<Text>(
                "time_to_tolerance_s",
                [summary
                    .time_to_tolerance_s
                    .map_or("never".to_string(), |t| format!("{t:.3}"))],
            )
            .with_component::<Text>(
                "success",
                [summary
                    .success
                    .map_or("no criterion".to_string(), |s| s.to_string())],
            )
            .with_component::<Text>("total_reward", [format!("{:.6}", summary.total_reward)])
            .with_component::<Text>(
                "self_collision_steps",
                [summary.self_collision_steps.to_string()],
            )
            .with_component::<Text>("work_j", [format!("{:.3}", summary.work_j)])
            .with_component::<Text>(
                "joint_speed_rms_end",
                [format!("{:.4}", summary.joint_speed_rms_end)],
            )
            .with_component::<Text>("torque_rms_end", [format!("{:.4}", summary.torque_rms_end)])
            .with_component::<Text>(
                "self_collision_steps_end",
                [summary.self_collision_steps_end.to_string()],
            )
            .with_component::<Text>(
                "feet_under_trunk_end",
                [summary.feet_under_trunk_end.to_string()],
            )
            .with_component::<Text>(
                "landing_ready",
                [summary
                    .landing_ready
                    .map_or("no criterion".to_string(), |s| s.to_string())],
            );
        self.rec
            .send_property("summary", &props)
            .map_err(|e| fail(one_line(e)))?;
        if let Some(td) = &summary.touchdown {
            // every field of the summary, as its JSON writes it
            let mut props = AnyValues::default();
            if let Ok(serde_json::Value::Object(fields)) = serde_json::to_value(td) {
                for (k, v) in fields {
                    let text = match v {
                        serde_json::Value::String(s) => s,
                        other => other.to_string(),
                    };
                    // serde's field names are never empty
                    if let Ok(field) = re_sdk::ComponentIdentifier::try_new(&k) {
                        props = props.with_component::<Text>(field, [text]);
                    }
                }
            }
            self.rec
                .send_property("touchdown", &props)
                .map_err(|e| fail(one_line(e)))?;
            // at the last frame's time, for the viewer's text view
            self.log(
                &path([layout::GROUND, "touchdown"]),
                &TextDocument::from_markdown(touchdown_text(td)),
            )
            .map_err(|e| fail(e.to_string()))?;
        }
        let timeout = match self.dest {
            Destination::File { .. } => Duration::MAX,
            Destination::Live { .. } => VIEWER_TIMEOUT,
        };
        self.rec
            .flush_with_timeout(timeout)
            .map_err(|e| fail(one_line(e)))?;
        if let Destination::File { path, tmp } = &self.dest {
            // drop the file sink, which writes the footer and closes the file
            self.rec.finalize_deferred_sinks();
            std::fs::rename(tmp, path).map_err(|e| fail(one_line(e)))?;
        }
        self.finished = true;
        Ok(RecordingStats {
            frames: self.frames,
            destination: self.dest.label(),
        })
    }
}

/// The touchdown summary for a person (markdown).
fn touchdown_text(td: &TouchdownSummary) -> String {
    let rebound = if td.impact_speed_mps > 0.0 {
        format!(
            "{:.0} % of the impact speed",
            100.0 * td.max_rebound_speed_mps / td.impact_speed_mps
        )
    } else {
        format!("{:.3} m/s", td.max_rebound_speed_mps)
    };
    let rest = td
        .rest_after_s
        .map_or("never".to_string(), |t| format!("{t:.2} s after contact"));
    format!(
        "# Touchdown: {}\n\n\
         - first contact at {:.3} s: {} ({})\n\
         - impact speed {:.3} m/s\n\
         - rebound {} ({:.3} m/s)\n\
         - attitude error at contact {} deg\n\
         - trunk, hip or thigh on the ground: {} steps; self-collision: {} steps\n\
         - at rest: {}\n",
        if td.landed { "landed" } else { "not landed" },
        td.contact_s,
        td.first_links.join(", "),
        if td.feet_first {
            "feet first"
        } else {
            "not feet first"
        },
        td.impact_speed_mps,
        rebound,
        td.max_rebound_speed_mps,
        fmt3(td.error_at_contact_deg),
        td.body_contact_steps,
        td.self_collision_steps,
        rest,
    )
}

fn fmt3(v: [f64; 3]) -> String {
    format!("[{:.3}, {:.3}, {:.3}]", v[0], v[1], v[2])
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // an unfinished file recording never appears under the requested name
        if let (false, Destination::File { tmp, .. }) = (self.finished, &self.dest) {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

impl FrameSink for Recorder {
    fn frame(&mut self, sim: &Sim, rec: &StepRecord<'_>) -> astrodog_sim::Result<()> {
        let rocks = if self.frames == 0 {
            self.log_rocks(sim.rocks())
        } else {
            Ok(())
        };
        rocks
            .and_then(|()| self.log_frame(sim.robot(), rec))
            .map_err(|e| SimError::Write {
                path: PathBuf::from(self.dest.label()),
                source: std::io::Error::other(e.to_string()),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viewer_addresses() {
        assert_eq!(
            viewer_url("127.0.0.1:9876").expect("host:port"),
            "rerun+http://127.0.0.1:9876/proxy"
        );
        let url = "rerun+http://localhost:9000/proxy";
        assert_eq!(viewer_url(url).expect("url"), url);
        for bad in ["", "localhost", ":9876", "host:port", "host:70000"] {
            let e = viewer_url(bad).expect_err(bad).to_string();
            assert!(e.starts_with("invalid viewer address"), "{bad}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn relative_pose_inverts_composition() {
        let parent_r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let parent_t = Vector3::new(0.1, -0.4, 2.0);
        let rel_r = UnitQuaternion::from_euler_angles(-0.5, 0.7, 0.05);
        let rel_t = Vector3::new(0.18, 0.05, -0.02);
        let child_r = parent_r * rel_r;
        let child_t = parent_t + parent_r * rel_t;
        let pack = |t: Vector3<f64>, r: UnitQuaternion<f64>| {
            let q = r.quaternion();
            [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
        };
        let (t, r) = relative(&pack(parent_t, parent_r), &pack(child_t, child_r));
        assert!((t - rel_t).norm() < 1e-12);
        assert!(r.angle_to(&rel_r) < 1e-12);
    }

    #[test]
    fn partial_name_sits_beside_the_target() {
        assert_eq!(
            partial_path(Path::new("/a/b/x.rrd")),
            PathBuf::from("/a/b/x.rrd.partial")
        );
    }
}
