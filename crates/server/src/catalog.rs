//! What a viewer can choose: the scenarios, and the policies that drive the joints
//! (the built-in zero policy, scripts, and trained policies through a [`PolicyLoader`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use astrodog_env::{CompliantLanding, Controller, ScriptController, ZeroPolicy};
use astrodog_sim::{InitialState, Robot, Scenario, Script};
use serde::Serialize;

use crate::error::{ClientError, ErrorCode, ServerError};
use crate::protocol::GroundPlane;

/// Id of the built-in zero policy.
pub const ZERO_POLICY: &str = "zero";
/// Id of the built-in compliant landing law (as the CLI's `--policy landing`).
pub const LANDING_POLICY: &str = "landing";
/// Prefix of script policy ids (`script/NAME` for `NAME.toml`).
pub const SCRIPT_PREFIX: &str = "script/";
/// Prefix of trained policy ids (`policy/NAME` for `NAME.safetensors`).
pub const TRAINED_PREFIX: &str = "policy/";

/// Turns a trained policy file into a controller. The server lists every
/// `policies/*.safetensors` and asks its loader; the CLI plugs in astrodog-train's
/// policies through [`crate::ServerConfig::policy_loader`].
pub trait PolicyLoader: Send + Sync {
    /// Whether `path` looks like a policy this build can load, for the listing; the
    /// reason when it cannot. Whether it fits a scenario is checked when an episode starts.
    fn check(&self, path: &Path) -> Result<(), String>;
    /// A controller for one episode of `robot` in `scenario`, starting from `init`.
    fn load(
        &self,
        path: &Path,
        robot: &Robot,
        scenario: &Scenario,
        init: &InitialState,
    ) -> Result<Box<dyn Controller>, String>;
}

/// The loader of a build without trained policies: every file is listed, none loads.
pub struct NoTrainedPolicies;

const NO_TRAINED: &str = "trained policies are not supported by this build yet";

impl PolicyLoader for NoTrainedPolicies {
    fn check(&self, _path: &Path) -> Result<(), String> {
        Err(NO_TRAINED.into())
    }
    fn load(
        &self,
        _: &Path,
        _: &Robot,
        _: &Scenario,
        _: &InitialState,
    ) -> Result<Box<dyn Controller>, String> {
        Err(NO_TRAINED.into())
    }
}

/// One selectable policy, as `/api/policies` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct PolicyInfo {
    /// Id to send in a `start` message.
    pub id: String,
    /// `builtin`, `script` or `trained`.
    pub kind: &'static str,
    /// One line for a person.
    pub description: String,
    /// Whether it can drive an episode.
    pub available: bool,
    /// Why not, when it cannot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// What drives the joints of one episode.
#[derive(Clone, Debug)]
pub enum PolicySource {
    /// The zero-action policy.
    Zero,
    /// The compliant landing law ([`CompliantLanding`]).
    Landing,
    /// A script file.
    Script {
        /// File stem.
        name: String,
        /// The parsed script.
        script: Arc<Script>,
    },
    /// A trained policy file, handed to the loader when the episode starts.
    Trained {
        /// The file.
        path: PathBuf,
    },
}

impl PolicySource {
    /// The controller for one episode.
    pub fn controller(
        &self,
        robot: &Robot,
        scenario: &Scenario,
        init: &InitialState,
        loader: &dyn PolicyLoader,
    ) -> Result<Box<dyn Controller>, String> {
        match self {
            PolicySource::Zero => Ok(Box::new(ZeroPolicy::new(robot))),
            PolicySource::Landing => Ok(Box::new(CompliantLanding::default())),
            PolicySource::Script { name, script } => Ok(Box::new(ScriptController::new(
                (**script).clone(),
                init.joints,
                name.clone(),
            ))),
            PolicySource::Trained { path } => loader.load(path, robot, scenario, init),
        }
    }
}

/// A scenario as `/api/scenarios` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioInfo {
    /// Id to send in a `start` message (the file stem).
    pub id: String,
    /// Control steps of an episode.
    pub num_steps: usize,
    /// The scenario's ground as the page draws it (absent in free flight), with the
    /// rocks of a rough ground as an episode from the scenario's own start lays them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground_plane: Option<GroundPlane>,
    /// The scenario file's contents.
    #[serde(flatten)]
    pub scenario: Scenario,
}

/// Scenarios and policies, read once at start-up.
pub struct Catalog {
    scenarios: BTreeMap<String, Scenario>,
    /// The grounds of the scenarios that have one, rocks included, by id.
    grounds: BTreeMap<String, GroundPlane>,
    policies: BTreeMap<String, (PolicyInfo, PolicySource)>,
}

/// A scenario's ground as listed: a rough one's rocks from a simulator built for it
/// (they depend on the robot's start), a bare plane without building one.
fn ground_of(s: &Scenario, robot: &Robot) -> astrodog_sim::Result<Option<GroundPlane>> {
    Ok(match &s.ground {
        Some(g) if g.roughness_m > 0.0 => GroundPlane::of_sim(s, &s.build_sim(robot, None)?),
        _ => GroundPlane::of(s),
    })
}

/// `*.EXT` files of a folder by stem, sorted; a missing folder is empty.
fn files_with_ext(dir: &Path, ext: &str) -> Result<Vec<(String, PathBuf)>, ServerError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(ServerError::ListDir {
                path: dir.to_path_buf(),
                source,
            })
        }
    };
    let mut out = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().and_then(|e| e.to_str()) != Some(ext) || !path.is_file() {
            continue;
        }
        if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
            out.push((stem.to_string(), path));
        }
    }
    out.sort();
    Ok(out)
}

impl Catalog {
    /// Reads the scenario files of `scenarios`, the scripts of `scripts` and the
    /// trained policies of `policies`. A file that does not load is skipped with a
    /// warning on stderr, so one bad file does not take the visualiser down.
    pub fn load(
        robot: &Robot,
        scenarios: &Path,
        scripts: &Path,
        policies: &Path,
        loader: &dyn PolicyLoader,
    ) -> Result<Self, ServerError> {
        let mut sc = BTreeMap::new();
        let mut grounds = BTreeMap::new();
        for (id, path) in files_with_ext(scenarios, "toml")? {
            match Scenario::from_file(&path)
                .and_then(|s| s.initial_state(robot).map(|_| s))
                .and_then(|s| ground_of(&s, robot).map(|g| (s, g)))
            {
                Ok((s, g)) => {
                    if let Some(g) = g {
                        grounds.insert(id.clone(), g);
                    }
                    sc.insert(id, s);
                }
                Err(e) => eprintln!("warning: skipping scenario: {e}"),
            }
        }
        if sc.is_empty() {
            return Err(ServerError::NoScenarios {
                path: scenarios.to_path_buf(),
            });
        }
        let mut policies_map = BTreeMap::new();
        policies_map.insert(
            ZERO_POLICY.to_string(),
            (
                PolicyInfo {
                    id: ZERO_POLICY.into(),
                    kind: "builtin",
                    description: "zero action: every joint held at the middle of its range".into(),
                    available: true,
                    reason: None,
                },
                PolicySource::Zero,
            ),
        );
        policies_map.insert(
            LANDING_POLICY.to_string(),
            (
                PolicyInfo {
                    id: LANDING_POLICY.into(),
                    kind: "builtin",
                    description: "compliant landing: holds its start pose until the ground is felt, then soft legs towards the stance".into(),
                    available: true,
                    reason: None,
                },
                PolicySource::Landing,
            ),
        );
        for (name, path) in files_with_ext(scripts, "toml")? {
            match Script::from_file(&path) {
                Ok(script) => {
                    let id = format!("{SCRIPT_PREFIX}{name}");
                    let info = PolicyInfo {
                        id: id.clone(),
                        kind: "script",
                        description: format!("scripted joint motion {}", path.display()),
                        available: true,
                        reason: None,
                    };
                    policies_map.insert(
                        id,
                        (
                            info,
                            PolicySource::Script {
                                name,
                                script: Arc::new(script),
                            },
                        ),
                    );
                }
                Err(e) => eprintln!("warning: skipping script: {e}"),
            }
        }
        for (name, path) in files_with_ext(policies, "safetensors")? {
            let id = format!("{TRAINED_PREFIX}{name}");
            let check = loader.check(&path);
            let info = PolicyInfo {
                id: id.clone(),
                kind: "trained",
                description: format!("trained policy {}", path.display()),
                available: check.is_ok(),
                reason: check.err(),
            };
            policies_map.insert(id, (info, PolicySource::Trained { path }));
        }
        Ok(Self {
            scenarios: sc,
            grounds,
            policies: policies_map,
        })
    }

    /// Every scenario, by id.
    pub fn scenarios(&self) -> Vec<ScenarioInfo> {
        self.scenarios
            .iter()
            .map(|(id, s)| ScenarioInfo {
                id: id.clone(),
                num_steps: s.num_steps(),
                ground_plane: self.grounds.get(id).cloned(),
                scenario: s.clone(),
            })
            .collect()
    }

    /// Every policy, the zero policy first, then the other built-in ones, scripts and
    /// trained policies by id.
    pub fn policies(&self) -> Vec<PolicyInfo> {
        let mut v: Vec<PolicyInfo> = self.policies.values().map(|(i, _)| i.clone()).collect();
        v.sort_by_key(|p| {
            (
                p.id != ZERO_POLICY,
                p.kind != "builtin",
                p.kind != "script",
                p.id.clone(),
            )
        });
        v
    }

    /// A scenario by id.
    pub fn scenario(&self, id: &str) -> Result<&Scenario, ClientError> {
        self.scenarios.get(id).ok_or_else(|| {
            ClientError::new(
                ErrorCode::UnknownScenario,
                format!(
                    "unknown scenario {id:?}; known: {}",
                    self.scenarios
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })
    }

    /// A policy that can drive an episode, by id.
    pub fn policy(&self, id: &str) -> Result<&PolicySource, ClientError> {
        let (info, source) = self.policies.get(id).ok_or_else(|| {
            ClientError::new(
                ErrorCode::UnknownPolicy,
                format!(
                    "unknown policy {id:?}; known: {}",
                    self.policies.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            )
        })?;
        if !info.available {
            return Err(ClientError::new(
                ErrorCode::PolicyUnavailable,
                format!(
                    "policy {id:?} cannot be used: {}",
                    info.reason.as_deref().unwrap_or("unavailable")
                ),
            ));
        }
        Ok(source)
    }
}
