//! The trajectory file (DESIGN.md's contract): the sink that streams it to disk frame
//! by frame, and its reader (astrodog's own files, or another simulator's).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use astrodog_sim::{
    Frame, GroundContact, Phase, Result, Robot, Scenario, SelfContact, Sim, SimError,
    TrajectoryHeader, JOINT_NAMES, NUM_JOINTS, TRAJECTORY_FORMAT,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::runner::{EpisodeSummary, FrameSink, StepRecord};

/// Writes `{"format":..., "frames":[...], "summary":{...}}` to a temporary file beside
/// the target and renames it into place on [`TrajectoryWriter::finish`], so a failed
/// run never leaves a half-written file under the requested name.
pub struct TrajectoryWriter {
    out: BufWriter<File>,
    tmp: PathBuf,
    path: PathBuf,
    frames: usize,
}

fn io_err(path: &Path, source: std::io::Error) -> SimError {
    SimError::Write {
        path: path.to_path_buf(),
        source,
    }
}

impl TrajectoryWriter {
    /// Creates the file and writes the header (with the scenario's perturbation).
    pub fn create(path: impl AsRef<Path>, sim: &Sim, scenario: &Scenario) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let tmp = path.with_extension("json.partial");
        let file = File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
        let mut out = BufWriter::new(file);
        let mut header =
            TrajectoryHeader::new(sim.robot(), &scenario.name, sim.config().control_hz);
        header.perturb = Some(&scenario.perturb);
        let h = serde_json::to_string(&header).map_err(|e| SimError::Config(e.to_string()))?;
        // open the header object and leave it open for frames and summary
        write!(out, "{},\"frames\":[", &h[..h.len() - 1]).map_err(|e| io_err(&tmp, e))?;
        Ok(Self {
            out,
            tmp,
            path,
            frames: 0,
        })
    }

    /// Closes the frame list, writes the summary and moves the file into place.
    pub fn finish(mut self, summary: &EpisodeSummary) -> Result<()> {
        let s = serde_json::to_string(summary).map_err(|e| SimError::Config(e.to_string()))?;
        write!(self.out, "],\"summary\":{s}}}").map_err(|e| io_err(&self.tmp, e))?;
        self.out.flush().map_err(|e| io_err(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| io_err(&self.path, e))
    }
}

impl Drop for TrajectoryWriter {
    fn drop(&mut self) {
        // after finish() the temporary name no longer exists; otherwise discard it
        let _ = std::fs::remove_file(&self.tmp);
    }
}

impl FrameSink for TrajectoryWriter {
    fn frame(&mut self, sim: &Sim, rec: &StepRecord<'_>) -> Result<()> {
        if self.frames > 0 {
            self.out.write_all(b",").map_err(|e| io_err(&self.tmp, e))?;
        }
        let r = rec.frame.record(sim.robot(), rec.reward);
        serde_json::to_writer(&mut self.out, &r).map_err(|e| SimError::Config(e.to_string()))?;
        self.frames += 1;
        Ok(())
    }
}

/// A trajectory file read back: its frames, as the simulator's own, and their rewards.
#[derive(Clone, Debug)]
pub struct TrajectoryFile {
    /// The scenario's name, when the file gives one.
    pub scenario: Option<String>,
    /// Control rate (Hz).
    pub control_hz: f64,
    /// What drove the joints, when the file's summary says.
    pub controller: Option<String>,
    /// The frames, the first at t = 0.
    pub frames: Vec<Frame>,
    /// Each frame's reward terms (empty where the file has none).
    pub rewards: Vec<BTreeMap<String, f64>>,
}

#[derive(Deserialize)]
struct RawFile {
    format: String,
    #[serde(default)]
    scenario: Option<String>,
    control_hz: f64,
    #[serde(default)]
    joint_names: Option<Vec<String>>,
    frames: Vec<RawFrame>,
    #[serde(default)]
    summary: Option<serde_json::Value>,
}

#[derive(Deserialize)]
struct RawFrame {
    t: f64,
    base_pos: [f64; 3],
    quat_wxyz: [f64; 4],
    q: [f64; NUM_JOINTS],
    qd: [f64; NUM_JOINTS],
    tau: [f64; NUM_JOINTS],
    #[serde(default)]
    base_angvel: [f64; 3],
    #[serde(default)]
    targets: Option<[f64; NUM_JOINTS]>,
    #[serde(default)]
    self_collisions: Vec<[String; 2]>,
    #[serde(default)]
    self_collision_depth_m: Vec<f64>,
    #[serde(default)]
    reward: BTreeMap<String, f64>,
    #[serde(default)]
    link_poses: Option<Vec<[f64; 7]>>,
    #[serde(default)]
    com: [f64; 3],
    #[serde(default)]
    linear_momentum: [f64; 3],
    #[serde(default)]
    angular_momentum: [f64; 3],
    #[serde(default)]
    angular_momentum_scale: f64,
    #[serde(default)]
    ground_contacts: Option<Vec<String>>,
    #[serde(default)]
    ground_force_n: Option<f64>,
    #[serde(default)]
    phase: Option<String>,
}

impl TrajectoryFile {
    /// Reads a trajectory file for a robot. The contract's fields are required
    /// (`format`, `control_hz`, and per frame `t`, `base_pos`, `quat_wxyz`, `q`, `qd`,
    /// `tau`); what another simulator may leave out is made here: link poses by forward
    /// kinematics from the base pose and the joint angles, the Euler angles from the
    /// attitude, the targets as the joint angles, momentum as zero (no drift measured).
    pub fn read(path: impl AsRef<Path>, robot: &Robot) -> Result<Self> {
        let path = path.as_ref();
        let bad = |reason: String| SimError::Trajectory {
            path: path.to_path_buf(),
            reason: astrodog_sim::one_line(&reason),
        };
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let raw: RawFile = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if raw.format != TRAJECTORY_FORMAT {
            return Err(bad(format!(
                "format is {:?}, not {TRAJECTORY_FORMAT:?}",
                raw.format
            )));
        }
        if !(raw.control_hz.is_finite() && raw.control_hz > 0.0) {
            return Err(bad(format!("control_hz is {}", raw.control_hz)));
        }
        if let Some(names) = &raw.joint_names {
            if names
                .iter()
                .map(String::as_str)
                .ne(JOINT_NAMES.iter().copied())
            {
                return Err(bad(format!(
                    "joint_names are not the robot's, in its order: {names:?}"
                )));
            }
        }
        if raw.frames.is_empty() {
            return Err(bad("no frames".into()));
        }
        let n_links = robot.links.len();
        let mut frames = Vec::with_capacity(raw.frames.len());
        let mut rewards = Vec::with_capacity(raw.frames.len());
        for (i, f) in raw.frames.into_iter().enumerate() {
            let at = |what: &str| bad(format!("frame {i} (t = {}): {what}", f.t));
            let prev = frames.last().map(|p: &Frame| p.t);
            if !f.t.is_finite() || prev.is_some_and(|p| f.t <= p) || (i == 0 && f.t != 0.0) {
                return Err(at("times must start at 0 and increase"));
            }
            let qn = Quaternion::new(
                f.quat_wxyz[0],
                f.quat_wxyz[1],
                f.quat_wxyz[2],
                f.quat_wxyz[3],
            );
            if qn.norm().is_nan() || qn.norm() <= 1e-9 {
                return Err(at("quat_wxyz is not a rotation"));
            }
            let att = UnitQuaternion::from_quaternion(qn);
            let base = Vector3::from(f.base_pos);
            let link_poses = match f.link_poses {
                Some(p) if p.len() == n_links => p,
                Some(p) => {
                    return Err(at(&format!(
                        "{} link poses for a robot of {n_links} links",
                        p.len()
                    )))
                }
                None => robot
                    .forward_kinematics(&f.q)
                    .iter()
                    .map(|p| {
                        let t = base + att * p.translation;
                        let r = att * p.rotation;
                        [t.x, t.y, t.z, r.w, r.i, r.j, r.k]
                    })
                    .collect(),
            };
            let mut self_collisions = Vec::with_capacity(f.self_collisions.len());
            for (k, [a, b]) in f.self_collisions.iter().enumerate() {
                let (Some(ia), Some(ib)) = (robot.link_index(a), robot.link_index(b)) else {
                    return Err(at(&format!(
                        "self_collisions names {a:?} and {b:?}, not both links of the robot"
                    )));
                };
                self_collisions.push(SelfContact {
                    links: [ia.min(ib), ia.max(ib)],
                    depth_m: f.self_collision_depth_m.get(k).copied().unwrap_or(0.0),
                });
            }
            let ground = match (&f.ground_contacts, f.ground_force_n) {
                (None, None) => None,
                (names, force) => {
                    let mut links = Vec::new();
                    for name in names.iter().flatten() {
                        let Some(i) = robot.link_index(name) else {
                            return Err(at(&format!(
                                "ground_contacts names {name:?}, not a link of the robot"
                            )));
                        };
                        links.push(i);
                    }
                    links.sort_unstable();
                    let phase = match f.phase.as_deref() {
                        None => Phase::default(),
                        Some(name) => Phase::from_name(name).ok_or_else(|| {
                            at(&format!(
                                "phase {name:?} is none of flight, landing and rest"
                            ))
                        })?,
                    };
                    Some(GroundContact {
                        links,
                        force_n: force.unwrap_or(0.0),
                        phase,
                    })
                }
            };
            let euler = astrodog_sim::attitude::to_euler(&att).map(f64::to_degrees);
            frames.push(Frame {
                t: f.t,
                base_pos: f.base_pos,
                quat_wxyz: [att.w, att.i, att.j, att.k],
                euler_deg: euler,
                base_angvel: f.base_angvel,
                q: f.q,
                qd: f.qd,
                tau: f.tau,
                targets: f.targets.unwrap_or(f.q),
                self_collisions,
                link_poses,
                com: f.com,
                linear_momentum: f.linear_momentum,
                angular_momentum: f.angular_momentum,
                angular_momentum_scale: f.angular_momentum_scale,
                ground,
            });
            rewards.push(f.reward);
        }
        let controller = raw
            .summary
            .as_ref()
            .and_then(|s| s.get("controller"))
            .and_then(|c| c.as_str())
            .map(str::to_string);
        Ok(Self {
            scenario: raw.scenario,
            control_hz: raw.control_hz,
            controller,
            frames,
            rewards,
        })
    }
}
