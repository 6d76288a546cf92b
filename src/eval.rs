//! `astrodog eval`: a policy on a scenario or an evaluation set, every episode through
//! the one stepping path, on every core; and `--robustness`, the same set swept over
//! perturbation levels.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use astrodog_env::{
    pair_frames, run_episode, Episode, EpisodeSummary, PairFrames, PerturbRanges, RewardConfig,
};
use astrodog_sim::{Fidelity, Perturbation, Robot, Scenario, Sim};
use astrodog_train::{build_controller, plot, ControllerSpec};

/// How many of the link pairs in contact the text report names.
const STRIKE_PAIRS_SHOWN: usize = 5;

/// The slowest first contact (m/s) whose rebound is reported as a fraction of it.
const MIN_IMPACT_MPS: f64 = 1e-3;

/// `astrodog eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Policy file (safetensors), `zero` (the zero-action policy) or `landing` (the compliant landing law).
    #[arg(long)]
    policy: String,
    /// Scenario file, or a directory of scenario files (an evaluation set).
    #[arg(long)]
    scenario: PathBuf,
    /// Episodes per scenario (they differ only when --sample draws actions).
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Seed for sampled actions, and for the perturbations `--robustness` draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sample actions from the policy instead of acting with its mean.
    #[arg(long)]
    sample: bool,
    /// Solver preset, overriding the scenarios': fast or accurate.
    #[arg(long)]
    fidelity: Option<String>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Also draw attitude error against time (PNG) for up to 12 of the episodes,
    /// evenly spread over the set; with --robustness, success against level.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Sweep each perturbation over levels on the set (tumble, latency, attitude
    /// noise, mass and inertia error, PD gain error, and all at once at the
    /// realistic level) and print success per level.
    #[arg(long)]
    robustness: bool,
    /// With --robustness: a second policy (or `zero`) swept beside the first.
    #[arg(long, requires = "robustness")]
    compare: Option<String>,
    /// Use only the first N scenarios of the set.
    #[arg(long)]
    limit: Option<usize>,
}

/// Collects one episode's per-axis attitude error against time for the plot.
struct ErrorTrace {
    goal: astrodog_sim::attitude::Goal,
    axes: ErrorCurves,
}

impl astrodog_env::FrameSink for ErrorTrace {
    fn frame(&mut self, _: &Sim, rec: &astrodog_env::StepRecord<'_>) -> astrodog_sim::Result<()> {
        let e = astrodog_env::attitude_error(rec.frame, &self.goal);
        for (k, a) in self.axes.iter_mut().enumerate() {
            a.push((rec.frame.t, e[k].to_degrees()));
        }
        Ok(())
    }
}

/// One episode of an evaluation.
#[derive(Serialize)]
struct EvalEpisode {
    scenario: String,
    episode: usize,
    #[serde(flatten)]
    summary: EpisodeSummary,
}

/// What a set of episodes adds up to.
#[derive(Serialize)]
struct Aggregate {
    success_rate: f64,
    /// Share of episodes ready to land at the end (see `EpisodeSummary::landing_ready`).
    landing_ready_rate: f64,
    mean_final_error_deg: [f64; 3],
    /// The largest start-to-target angle among the successful episodes (deg).
    largest_corrected_deg: f64,
    /// Time from which the attitude stays within the tolerance, over the successful
    /// episodes: mean and worst (s).
    mean_time_to_tolerance_s: f64,
    worst_time_to_tolerance_s: f64,
    /// The largest error on an axis the maneuver does not turn, over the episodes that
    /// turn at all (deg).
    max_cross_axis_error_deg: f64,
    /// Mechanical work per maneuver (J), mean over the episodes.
    mean_work_j: f64,
    /// Joint speed rms over the last second (rad/s): mean and median over episodes.
    mean_joint_speed_rms_end: f64,
    median_joint_speed_rms_end: f64,
    /// Drive torque rms over the last second (N m), mean over episodes.
    mean_torque_rms_end: f64,
    /// Frames over all the episodes (each episode's steps and its first frame): what
    /// the self-collision shares divide by.
    frames: usize,
    /// Share of all frames with a self-collision.
    self_collision_frame_fraction: f64,
    /// Which links struck, summed over the episodes, most frames first.
    self_collision_pairs: Vec<PairFrames>,
    /// Over the episodes of scenarios with a ground (None without any): the share that
    /// landed (see `TouchdownSummary::landed`; an episode that never touched did not).
    #[serde(skip_serializing_if = "Option::is_none")]
    landed_rate: Option<f64>,
    /// Over those that touched: the largest rebound speed as a fraction of the impact
    /// speed (of those that touched at [`MIN_IMPACT_MPS`] or faster: a slower first
    /// contact, a leg brushing the ground, has no meaningful fraction), and the longest
    /// time from the first contact to rest (s; None if one never came to rest).
    #[serde(skip_serializing_if = "Option::is_none")]
    worst_rebound_fraction: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    worst_rest_after_s: Option<Option<f64>>,
    /// Over the episodes of scenarios with a ground: the share whose attitude error at
    /// the first contact was within the success tolerance on every axis.
    #[serde(skip_serializing_if = "Option::is_none")]
    contact_within_tolerance_rate: Option<f64>,
    /// Over the hops (scenarios with a `[hop]`): the median absolute error of the
    /// flight time (s), the median and largest distance from the commanded touchdown
    /// (m), and the median and largest tumble at liftoff (deg/s, largest axis).
    #[serde(skip_serializing_if = "Option::is_none")]
    hops: Option<HopAggregate>,
    /// Over the episodes whose controller has a landing hold: the median time it
    /// started (s), and the share that started it early, before its seconds before
    /// the landing ([`astrodog_env::Hold::handover_deg`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    median_hold_start_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    early_handover_rate: Option<f64>,
}

/// What the hops of an eval set did, against what was commanded.
#[derive(Serialize)]
struct HopAggregate {
    took_off_rate: f64,
    median_flight_error_s: f64,
    median_distance_error_m: f64,
    worst_distance_error_m: f64,
    median_tumble_dps: f64,
    worst_tumble_dps: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn hop_aggregate(hops: &[&astrodog_env::HopSummary]) -> Option<HopAggregate> {
    if hops.is_empty() {
        return None;
    }
    let flown: Vec<_> = hops.iter().filter(|h| h.takeoff_s.is_some()).collect();
    let tumble: Vec<f64> = flown
        .iter()
        .map(|h| h.tumble_dps.iter().map(|x| x.abs()).fold(0.0, f64::max))
        .collect();
    let dist: Vec<f64> = flown.iter().filter_map(|h| h.distance_error_m).collect();
    Some(HopAggregate {
        took_off_rate: flown.len() as f64 / hops.len() as f64,
        median_flight_error_s: median(
            flown
                .iter()
                .filter_map(|h| h.flight_s.map(|f| (f - h.commanded_flight_s).abs()))
                .collect(),
        ),
        median_distance_error_m: median(dist.clone()),
        worst_distance_error_m: dist.iter().copied().fold(0.0, f64::max),
        median_tumble_dps: median(tumble.clone()),
        worst_tumble_dps: tumble.iter().copied().fold(0.0, f64::max),
    })
}

#[derive(Serialize)]
struct EvalReport {
    policy: String,
    fidelity: Option<String>,
    episodes: Vec<EvalEpisode>,
    #[serde(flatten)]
    aggregate: Aggregate,
}

fn scenario_files(path: &Path) -> Result<Vec<PathBuf>> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("no scenario files (*.toml) in {}", path.display());
        }
        Ok(files)
    } else {
        Ok(vec![path.to_path_buf()])
    }
}

/// The scenarios of a set, each checked to have a success criterion.
fn load_set(path: &Path, limit: Option<usize>) -> Result<Vec<Scenario>> {
    let mut files = scenario_files(path)?;
    if let Some(n) = limit {
        if n == 0 {
            bail!("--limit must be at least 1");
        }
        files.truncate(n);
    }
    let scenarios: Vec<Scenario> = files
        .iter()
        .map(Scenario::from_file)
        .collect::<Result<_, _>>()?;
    if let Some(sc) = scenarios.iter().find(|s| s.success.is_none()) {
        bail!(
            "scenario {} has no [success] criterion to evaluate against",
            sc.name
        );
    }
    Ok(scenarios)
}

/// Per-axis attitude error against time, `(t s, error deg)`, for the plot.
type ErrorCurves = [Vec<(f64, f64)>; 3];

/// One episode: the controller and the simulator built the one way every command
/// builds them, run by the one runner.
fn run_one(
    robot: &Robot,
    sc: &Scenario,
    spec: &ControllerSpec,
    fidelity: Option<Fidelity>,
    trace: bool,
) -> Result<(EpisodeSummary, Option<ErrorCurves>)> {
    let mut controller = build_controller(spec, robot, sc)?;
    let sim = sc.build_sim(robot, fidelity)?;
    let mut episode = Episode::new(sim, sc.clone());
    let mut tr = ErrorTrace {
        goal: sc.goal(),
        axes: Default::default(),
    };
    let mut sinks: Vec<&mut dyn astrodog_env::FrameSink> = Vec::new();
    if trace {
        sinks.push(&mut tr);
    }
    let summary = run_episode(
        &mut episode,
        controller.as_mut(),
        RewardConfig::default(),
        &mut sinks,
    )?;
    Ok((summary, trace.then_some(tr.axes)))
}

fn start_to_target_deg(sc: &Scenario) -> f64 {
    let q = |d: [f64; 3]| astrodog_sim::attitude::from_euler(d.map(f64::to_radians));
    q(sc.initial.attitude_deg)
        .angle_to(&q(sc.target.attitude_deg))
        .to_degrees()
}

fn aggregate(episodes: &[(&Scenario, &EpisodeSummary)]) -> Aggregate {
    let n = episodes.len().max(1) as f64;
    let successes = episodes
        .iter()
        .filter(|e| e.1.success == Some(true))
        .count() as f64;
    let ready = episodes
        .iter()
        .filter(|e| e.1.landing_ready == Some(true))
        .count() as f64;
    let mut mean_err = [0.0; 3];
    for e in episodes {
        for (m, x) in mean_err.iter_mut().zip(e.1.final_error_deg) {
            *m += x.abs() / n;
        }
    }
    let won: Vec<(f64, f64)> = episodes
        .iter()
        .filter(|e| e.1.success == Some(true))
        .map(|e| {
            (
                start_to_target_deg(e.0),
                e.1.time_to_tolerance_s.unwrap_or(f64::NAN),
            )
        })
        .collect();
    let speeds: Vec<f64> = episodes.iter().map(|e| e.1.joint_speed_rms_end).collect();
    let grounded: Vec<_> = episodes.iter().filter(|e| e.0.ground.is_some()).collect();
    let touched: Vec<_> = grounded
        .iter()
        .filter_map(|e| e.1.touchdown.as_ref())
        .collect();
    let landed = touched.iter().filter(|t| t.landed).count();
    let frames: usize = episodes.iter().map(|e| e.1.steps + 1).sum();
    let collisions: usize = episodes.iter().map(|e| e.1.self_collision_steps).sum();
    let holds: Vec<f64> = episodes.iter().filter_map(|e| e.1.hold_start_s).collect();
    let early = episodes.iter().filter(|e| e.1.early_handover).count();
    Aggregate {
        median_hold_start_s: (!holds.is_empty()).then(|| median(holds.clone())),
        early_handover_rate: (!holds.is_empty()).then(|| early as f64 / holds.len() as f64),
        success_rate: successes / n,
        landing_ready_rate: ready / n,
        mean_final_error_deg: mean_err,
        largest_corrected_deg: won.iter().map(|w| w.0).fold(0.0, f64::max),
        // a float sum starts at -0.0: fold from +0.0 so that none reads "-0.00 s"
        mean_time_to_tolerance_s: won.iter().map(|w| w.1).fold(0.0, |a, b| a + b)
            / won.len().max(1) as f64,
        worst_time_to_tolerance_s: won.iter().map(|w| w.1).fold(0.0, f64::max),
        // an episode whose start is its target turns no axis: nothing is cross-axis there
        max_cross_axis_error_deg: episodes
            .iter()
            .filter(|e| start_to_target_deg(e.0) > 1e-9)
            .map(|e| e.1.max_cross_axis_error_deg)
            .fold(0.0, f64::max),
        mean_work_j: episodes.iter().map(|e| e.1.work_j).sum::<f64>() / n,
        mean_joint_speed_rms_end: speeds.iter().sum::<f64>() / n,
        median_joint_speed_rms_end: median(speeds.clone()),
        mean_torque_rms_end: episodes.iter().map(|e| e.1.torque_rms_end).sum::<f64>() / n,
        frames,
        self_collision_frame_fraction: collisions as f64 / frames.max(1) as f64,
        self_collision_pairs: {
            let mut counts = std::collections::BTreeMap::new();
            for p in episodes.iter().flat_map(|e| &e.1.self_collision_pairs) {
                *counts.entry(p.links.clone()).or_insert(0) += p.frames;
            }
            pair_frames(&counts)
        },
        landed_rate: (!grounded.is_empty()).then(|| landed as f64 / grounded.len() as f64),
        worst_rebound_fraction: (!touched.is_empty()).then(|| {
            touched
                .iter()
                .filter(|t| t.impact_speed_mps >= MIN_IMPACT_MPS)
                .map(|t| t.max_rebound_speed_mps / t.impact_speed_mps)
                .fold(0.0, f64::max)
        }),
        worst_rest_after_s: (!touched.is_empty()).then(|| {
            touched
                .iter()
                .map(|t| t.rest_after_s)
                .try_fold(0.0, |w: f64, r| r.map(|r| w.max(r)))
        }),
        contact_within_tolerance_rate: (!grounded.is_empty()).then(|| {
            grounded
                .iter()
                .filter(|e| {
                    let tol =
                        e.0.success
                            .as_ref()
                            .map_or(f64::INFINITY, |s| s.tolerance_deg);
                    e.1.touchdown
                        .as_ref()
                        .is_some_and(|t| t.error_at_contact_deg.iter().all(|x| x.abs() <= tol))
                })
                .count() as f64
                / grounded.len() as f64
        }),
        hops: hop_aggregate(
            &episodes
                .iter()
                .filter_map(|e| e.1.hop.as_ref())
                .collect::<Vec<_>>(),
        ),
    }
}

/// A printed time that is never "-0.00".
/// `x` with `prec` decimals, never a negative zero such as `-0.00`.
fn num(x: f64, prec: usize) -> String {
    let s = format!("{x:.prec$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Runs `eval`: every scenario, every episode, through the one runner.
pub fn eval_cmd(args: EvalArgs, robot: Robot) -> Result<()> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let fidelity = args.fidelity.as_deref().map(Fidelity::parse).transpose()?;
    let scenarios = load_set(&args.scenario, args.limit)?;
    if args.robustness {
        return robustness(&args, &robot, &scenarios, fidelity);
    }
    let total = scenarios.len() * args.episodes;
    let plotted = total.min(12);
    // episode indices drawn in the plot, evenly spread over the set
    let in_plot = |i: usize| {
        args.plot.is_some() && (0..plotted).any(|k| k * (total - 1) / (plotted - 1).max(1) == i)
    };
    let jobs: Vec<(usize, &Scenario, usize)> = scenarios
        .iter()
        .flat_map(|sc| (0..args.episodes).map(move |ep| (sc, ep)))
        .enumerate()
        .map(|(i, (sc, ep))| (i, sc, ep))
        .collect();
    let results: Vec<_> = jobs
        .par_iter()
        .map(|&(i, sc, ep)| {
            let spec = match ControllerSpec::from_args(None, Some(&args.policy)) {
                ControllerSpec::Policy { path, .. } => ControllerSpec::Policy {
                    path,
                    sample: args.sample.then(|| args.seed.wrapping_add(ep as u64)),
                },
                other => other,
            };
            run_one(&robot, sc, &spec, fidelity, in_plot(i))
        })
        .collect::<Result<_>>()?;
    let mut curves: Vec<plot::Curve> = Vec::new();
    let mut tolerance: f64 = 0.0;
    let mut episodes = Vec::new();
    for (&(_, sc, ep), (summary, trace)) in jobs.iter().zip(results) {
        if let Some(axes) = trace {
            let [r, p, y] = sc.initial.attitude_deg;
            let [tr, tp, ty] = sc.target.attitude_deg;
            curves.push((
                format!("{r:.0}/{p:.0}/{y:.0} -> {tr:.0}/{tp:.0}/{ty:.0}"),
                axes,
            ));
            tolerance = tolerance.max(sc.success.as_ref().map_or(0.0, |s| s.tolerance_deg));
        }
        episodes.push(EvalEpisode {
            scenario: sc.name.clone(),
            episode: ep,
            summary,
        });
    }
    if let Some(path) = &args.plot {
        let title = format!(
            "{}: {} of {} episodes{}",
            args.policy,
            curves.len(),
            total,
            args.fidelity
                .as_ref()
                .map_or(String::new(), |f| format!(", {f} fidelity"))
        );
        plot::attitude_plot(&curves, &title, tolerance, path)?;
    }
    let pairs: Vec<(&Scenario, &EpisodeSummary)> = jobs
        .iter()
        .zip(&episodes)
        .map(|(j, e)| (j.1, &e.summary))
        .collect();
    let aggregate = aggregate(&pairs);
    let report = EvalReport {
        policy: args.policy.clone(),
        fidelity: args.fidelity.clone(),
        episodes,
        aggregate,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    for e in &report.episodes {
        let s = &e.summary;
        println!(
            "{:<28} final roll {:>7} pitch {:>7} yaw {:>7} deg  work {:>6.0} J  end {:>4.2} rad/s  {}{}{}{}",
            e.scenario,
            num(s.final_error_deg[0], 2),
            num(s.final_error_deg[1], 2),
            num(s.final_error_deg[2], 2),
            s.work_j,
            s.joint_speed_rms_end,
            if s.success == Some(true) {
                "success"
            } else {
                "fail"
            },
            if s.landing_ready == Some(true) {
                ", landing-ready"
            } else {
                ""
            },
            s.hold_start_s
                .map_or(String::new(), |t| format!(", hold from {t:.2} s")),
            match &s.touchdown {
                Some(t) if t.landed => ", landed".to_string(),
                Some(t) => format!(
                    ", not landed (rebound {:.3} of {:.3} m/s, rest {})",
                    t.max_rebound_speed_mps,
                    t.impact_speed_mps,
                    t.rest_after_s
                        .map_or("never".to_string(), |r| format!("after {r:.1} s"))
                ),
                None => String::new(),
            }
        );
    }
    let a = &report.aggregate;
    println!(
        "success rate {:.1}% over {} episodes; landing-ready {:.1}%; largest angle corrected {:.0} deg; within tolerance after {} s on average, {} s at worst; largest cross-axis error {:.1} deg; work {:.0} J per maneuver; joint speed rms over the last second {:.2} rad/s (median); self-collision in {:.2}% of frames",
        a.success_rate * 100.0,
        report.episodes.len(),
        a.landing_ready_rate * 100.0,
        a.largest_corrected_deg,
        num(a.mean_time_to_tolerance_s, 2),
        num(a.worst_time_to_tolerance_s, 2),
        a.max_cross_axis_error_deg,
        a.mean_work_j,
        a.median_joint_speed_rms_end,
        a.self_collision_frame_fraction * 100.0
    );
    if !a.self_collision_pairs.is_empty() {
        let shown: Vec<String> = a
            .self_collision_pairs
            .iter()
            .take(STRIKE_PAIRS_SHOWN)
            .map(|p| {
                format!(
                    "{}-{} {:.2}%",
                    p.links[0],
                    p.links[1],
                    p.frames as f64 / a.frames.max(1) as f64 * 100.0
                )
            })
            .collect();
        println!(
            "link pairs in contact (share of frames): {}{}",
            shown.join(", "),
            if a.self_collision_pairs.len() > STRIKE_PAIRS_SHOWN {
                format!(
                    ", {} pairs more",
                    a.self_collision_pairs.len() - STRIKE_PAIRS_SHOWN
                )
            } else {
                String::new()
            }
        );
    }
    if let (Some(t), Some(early)) = (a.median_hold_start_s, a.early_handover_rate) {
        println!(
            "landing hold from {t:.2} s (median); handed over early in {:.1}%",
            early * 100.0
        );
    }
    if let Some(rate) = a.landed_rate {
        println!(
            "landed {:.1}%; largest rebound {:.1}% of the impact speed; {}",
            rate * 100.0,
            a.worst_rebound_fraction.unwrap_or(0.0) * 100.0,
            match a.worst_rest_after_s {
                Some(Some(r)) => format!("at rest within {r:.1} s of the first contact"),
                Some(None) => "some never came to rest".to_string(),
                None => "none touched the ground".to_string(),
            }
        );
    }
    if let Some(rate) = a.contact_within_tolerance_rate {
        println!(
            "attitude at the first contact within tolerance: {:.1}%",
            rate * 100.0
        );
    }
    if let Some(h) = &a.hops {
        println!(
            "hops: {:.1}% took off; flight time off by {:.2} s, touchdown {:.2} m from the commanded one (median; at worst {:.2} m); tumble at liftoff {:.1} deg/s (median; at worst {:.1})",
            h.took_off_rate * 100.0,
            h.median_flight_error_s,
            h.median_distance_error_m,
            h.worst_distance_error_m,
            h.median_tumble_dps,
            h.worst_tumble_dps
        );
    }
    Ok(())
}

/// The tumble of the realistic level (deg/s per axis).
pub const REALISTIC_TUMBLE_DPS: f64 = 10.0;

/// One perturbation family of the sweep.
struct Family {
    name: &'static str,
    unit: &'static str,
    levels: Vec<f64>,
}

fn families() -> Vec<Family> {
    vec![
        Family {
            name: "tumble at takeoff",
            unit: "deg/s per axis (up to)",
            levels: vec![0.0, 2.0, 5.0, 10.0, 20.0],
        },
        Family {
            name: "latency",
            unit: "ms (whole 240 Hz steps, at least)",
            levels: vec![0.0, 10.0, 20.0, 40.0],
        },
        Family {
            name: "attitude noise",
            unit: "deg rms per axis",
            levels: vec![0.0, 1.0, 2.0, 5.0],
        },
        Family {
            name: "mass and inertia error",
            unit: "% (sign alternating)",
            levels: vec![0.0, 10.0, 20.0, 30.0],
        },
        Family {
            name: "PD gain error",
            unit: "% (Kp and Kd, random sign)",
            levels: vec![0.0, 10.0, 20.0, 30.0],
        },
        Family {
            name: "all at once",
            unit: "0 = nominal, 1 = realistic level",
            levels: vec![0.0, 1.0],
        },
    ]
}

/// Scenario `i` of the set at one level of one family: the scenario's own
/// perturbation and tumble replaced by the level's, drawn from (seed, family, i).
fn at_level(sc: &Scenario, family: usize, level: f64, i: usize, seed: u64) -> Scenario {
    let mut s = sc.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(
        seed ^ (family as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (i as u64) << 20,
    );
    let sym = |rng: &mut ChaCha8Rng, h: f64| -> [f64; 3] {
        std::array::from_fn(|_| {
            if h > 0.0 {
                rng.random_range(-h..=h)
            } else {
                0.0
            }
        })
    };
    s.perturb = Perturbation {
        seed: rng.random(),
        ..Perturbation::default()
    };
    s.initial.body_rate_dps = [0.0; 3];
    let hz = s.control_hz;
    let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
    let fraction = level / 100.0;
    match family {
        0 => s.initial.body_rate_dps = sym(&mut rng, level),
        1 => {
            let steps = (level / 1000.0 * hz - 1e-9).ceil().max(0.0);
            s.perturb.latency_s = steps / hz;
        }
        2 => s.perturb.attitude_noise_deg = level,
        3 => {
            s.perturb.mass_scale = 1.0 + sign * fraction;
            s.perturb.inertia_scale = 1.0 + sign * fraction;
        }
        4 => {
            let mut pick = || if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            s.perturb.kp_scale = 1.0 + pick() * fraction;
            s.perturb.kd_scale = 1.0 + pick() * fraction;
        }
        _ => {
            if level > 0.0 {
                s.perturb = PerturbRanges::realistic().draw(&mut rng, hz);
                s.initial.body_rate_dps = sym(&mut rng, REALISTIC_TUMBLE_DPS);
            }
        }
    }
    s
}

#[derive(Serialize)]
struct LevelResult {
    level: f64,
    policy: String,
    success_rate: f64,
    landing_ready_rate: f64,
    mean_work_j: f64,
}

#[derive(Serialize)]
struct FamilyResult {
    family: String,
    unit: String,
    levels: Vec<LevelResult>,
}

fn robustness(
    args: &EvalArgs,
    robot: &Robot,
    scenarios: &[Scenario],
    fidelity: Option<Fidelity>,
) -> Result<()> {
    let mut policies = vec![args.policy.clone()];
    policies.extend(args.compare.clone());
    let fams = families();
    let mut jobs = Vec::new();
    for (f, fam) in fams.iter().enumerate() {
        for &level in &fam.levels {
            for (pi, p) in policies.iter().enumerate() {
                for (i, sc) in scenarios.iter().enumerate() {
                    jobs.push((
                        f,
                        level,
                        pi,
                        p.clone(),
                        at_level(sc, f, level, i, args.seed),
                    ));
                }
            }
        }
    }
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let results: Vec<EpisodeSummary> = jobs
        .par_iter()
        .map(|(_, _, _, p, sc)| {
            let spec = ControllerSpec::from_args(None, Some(p));
            let r = run_one(robot, sc, &spec, fidelity, false).map(|r| r.0);
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let mut out = Vec::new();
    for (f, fam) in fams.iter().enumerate() {
        let mut levels = Vec::new();
        for &level in &fam.levels {
            for (pi, p) in policies.iter().enumerate() {
                let eps: Vec<(&Scenario, &EpisodeSummary)> = jobs
                    .iter()
                    .zip(&results)
                    .filter(|(j, _)| j.0 == f && j.1 == level && j.2 == pi)
                    .map(|(j, r)| (&j.4, r))
                    .collect();
                let a = aggregate(&eps);
                levels.push(LevelResult {
                    level,
                    policy: p.clone(),
                    success_rate: a.success_rate,
                    landing_ready_rate: a.landing_ready_rate,
                    mean_work_j: a.mean_work_j,
                });
            }
        }
        out.push(FamilyResult {
            family: fam.name.into(),
            unit: fam.unit.into(),
            levels,
        });
    }
    if let Some(path) = &args.plot {
        let plotted: Vec<plot::SweepFamily> = out
            .iter()
            .map(|f| {
                let lines = policies
                    .iter()
                    .map(|p| {
                        let name = Path::new(p)
                            .file_stem()
                            .map_or(p.clone(), |s| s.to_string_lossy().into_owned());
                        let pts = f
                            .levels
                            .iter()
                            .filter(|l| &l.policy == p)
                            .map(|l| (l.level, l.success_rate))
                            .collect();
                        (name, pts)
                    })
                    .collect();
                (f.family.clone(), f.unit.clone(), lines)
            })
            .collect();
        let title = format!(
            "success against perturbation level: {} starts of {}{}",
            scenarios.len(),
            args.scenario.display(),
            args.fidelity
                .as_ref()
                .map_or(String::new(), |f| format!(", {f} fidelity"))
        );
        plot::robustness_plot(&plotted, &title, path)?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({"scenarios": scenarios.len(), "families": out})
        );
        return Ok(());
    }
    println!(
        "| perturbation | level | {} |",
        policies
            .iter()
            .map(|p| format!("{p}: success / landing-ready / work J"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|---|{}", "---|".repeat(policies.len()));
    for f in &out {
        for &level in &fams
            .iter()
            .find(|x| x.name == f.family)
            .expect("family")
            .levels
        {
            let cells: Vec<String> = f
                .levels
                .iter()
                .filter(|l| l.level == level)
                .map(|l| {
                    format!(
                        "{:.0}% / {:.0}% / {:.0}",
                        l.success_rate * 100.0,
                        l.landing_ready_rate * 100.0,
                        l.mean_work_j
                    )
                })
                .collect();
            println!("| {} | {level} | {} |", f.family, cells.join(" | "));
        }
    }
    Ok(())
}
