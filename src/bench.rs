//! `astrodog bench`: speed and accuracy of the simulator on one thread.
//!
//! The motion is the vigorous 12-joint script (tests/scenarios/scripts/vigorous.toml)
//! for 8 s from a level start in the asteroid's gravity; accuracy is the largest angle
//! between the simulated trunk attitude and the attitude conservation of momentum
//! implies for the recorded joint motion (astrodog_sim::reference, no rapier).

use std::time::Instant;

use anyhow::Result;
use serde::Serialize;

use astrodog_env::{
    CompliantLanding, Controller, RewardConfig, ScriptController, Stepper, ZeroPolicy,
};
use astrodog_sim::{
    reference, Fidelity, Frame, Robot, Scenario, Script, SelfCollision, Sim, SimConfig,
};

const SCENARIO: &str = include_str!("../tests/scenarios/cat_righting.toml");
const JUMP: &str = include_str!("../tests/scenarios/hop.toml");
const LANDING: &str = include_str!("../tests/scenarios/eval/landing/landing_s0_000.toml");
const SCRIPT: &str = include_str!("../tests/scenarios/scripts/vigorous.toml");

/// One measured configuration.
#[derive(Serialize)]
struct Measure {
    label: String,
    substeps: usize,
    momentum_projection: bool,
    self_collision: SelfCollision,
    steps_per_s: f64,
    us_per_step: f64,
    max_attitude_error_deg: f64,
    angular_momentum_drift: f64,
    self_collision_steps: usize,
}

fn measure(robot: &Robot, cfg: SimConfig, seconds: f64, label: &str) -> Result<Measure> {
    let sc = Scenario::from_toml(SCENARIO, "cat_righting")?;
    let script = Script::from_toml(SCRIPT, "vigorous")?;
    let init = sc.initial_state(robot)?;
    let sim = Sim::new(robot.clone(), cfg.clone(), &init)?;
    // the one stepping path every command takes, with the script as its controller
    let mut controller = ScriptController::new(script, init.joints, "vigorous");
    let mut stepper = Stepper::new(sim, sc, RewardConfig::default(), 1);
    let steps = (seconds * cfg.control_hz).round() as usize;
    let mut frames: Vec<Frame> = Vec::with_capacity(steps + 1);
    frames.push(stepper.sim().frame());
    let mut busy = 0.0;
    let mut collisions = 0;
    for _ in 1..=steps {
        let start = Instant::now();
        stepper.control_step(&mut controller)?;
        busy += start.elapsed().as_secs_f64();
        let f = stepper.sim().frame();
        if !f.self_collisions.is_empty() {
            collisions += 1;
        }
        frames.push(f);
    }
    let (_, errs) = reference::attitude_errors(robot, &frames, 4);
    let l0 = nalgebra::Vector3::from(frames[0].angular_momentum);
    let scale = frames
        .iter()
        .map(|f| f.angular_momentum_scale)
        .fold(0.0, f64::max);
    let drift = frames
        .iter()
        .map(|f| (nalgebra::Vector3::from(f.angular_momentum) - l0).norm())
        .fold(0.0, f64::max);
    Ok(Measure {
        label: label.into(),
        substeps: cfg.physics_steps * cfg.solver_iterations,
        momentum_projection: cfg.momentum_projection,
        self_collision: cfg.self_collision,
        steps_per_s: steps as f64 / busy,
        us_per_step: busy / steps as f64 * 1e6,
        max_attitude_error_deg: errs.iter().copied().fold(0.0, f64::max),
        angular_momentum_drift: drift / scale,
        self_collision_steps: collisions,
    })
}

/// The cost of a control step on the ground: the links' contacts with it go through
/// rapier's solver, and the momentum projection stands aside while the ground pushes.
#[derive(Serialize)]
struct GroundMeasure {
    label: String,
    steps_per_s: f64,
    us_per_step: f64,
    /// Share of the control steps with a link on the ground.
    on_ground_share: f64,
}

fn measure_ground(
    robot: &Robot,
    text: &str,
    controller: &mut dyn Controller,
    seconds: f64,
    label: &str,
) -> Result<GroundMeasure> {
    let sc = Scenario::from_toml(text, label)?;
    let sim = sc.build_sim(robot, None)?;
    let steps = ((seconds * sc.control_hz).round() as usize).min(sc.num_steps());
    let mut stepper = Stepper::for_controller(sim, sc, RewardConfig::default(), controller);
    let (mut busy, mut grounded) = (0.0, 0usize);
    for _ in 0..steps {
        let start = Instant::now();
        stepper.control_step(controller)?;
        busy += start.elapsed().as_secs_f64();
        grounded += usize::from(!stepper.sim().ground_links().is_empty());
    }
    Ok(GroundMeasure {
        label: label.into(),
        steps_per_s: steps as f64 / busy,
        us_per_step: busy / steps as f64 * 1e6,
        on_ground_share: grounded as f64 / steps.max(1) as f64,
    })
}

#[derive(Serialize)]
struct Report {
    machine: String,
    threads: usize,
    /// Default configuration (fast, self-collision resolved, projection on).
    steps_per_s: f64,
    us_per_step: f64,
    max_attitude_error_deg: f64,
    steps_per_s_no_self_collision: f64,
    us_per_step_no_self_collision: f64,
    accurate_steps_per_s: f64,
    accurate_max_attitude_error_deg: f64,
    /// Angular-momentum drift over the motion without the projection, relative to its natural scale.
    momentum_drift_no_projection: f64,
    curve: Vec<Measure>,
    /// Momentum drift without the projection, in zero gravity, by self-collision treatment.
    drift: Vec<Measure>,
    /// Fast fidelity on the ground: standing, landing, a whole jump.
    ground: Vec<GroundMeasure>,
}

pub fn run(robot: Robot, json: bool, seconds: f64) -> Result<()> {
    anyhow::ensure!(
        seconds.is_finite() && seconds > 0.0 && seconds <= 600.0,
        "--seconds must be in (0, 600]"
    );
    let base = SimConfig::default();
    let fast = measure(&robot, base.clone(), seconds, "fast")?;
    let off = measure(
        &robot,
        SimConfig {
            self_collision: SelfCollision::Off,
            ..base.clone()
        },
        seconds,
        "fast, self-collision off",
    )?;
    let accurate = measure(
        &robot,
        base.clone().with_fidelity(Fidelity::Accurate),
        seconds,
        "accurate",
    )?;
    let mut curve = Vec::new();
    for n in [1usize, 2, 4, 8, 16] {
        for proj in [false, true] {
            let cfg = SimConfig {
                solver_iterations: n,
                momentum_projection: proj,
                ..base.clone()
            };
            curve.push(measure(
                &robot,
                cfg,
                seconds,
                &format!("N={n}{}", if proj { " +projection" } else { "" }),
            )?);
        }
    }
    // momentum drift of the physics itself (no projection) by self-collision treatment
    let mut drift = Vec::new();
    for sc in [
        SelfCollision::Off,
        SelfCollision::Rapier,
        SelfCollision::Resolve,
    ] {
        for n in [1usize, 4, 8, 16] {
            let cfg = SimConfig {
                solver_iterations: n,
                momentum_projection: false,
                self_collision: sc,
                gravity: [0.0; 3],
                ..base.clone()
            };
            drift.push(measure(
                &robot,
                cfg,
                seconds,
                &format!("{sc:?} N={n}, no projection, zero g"),
            )?);
        }
    }
    // on the ground: standing in the crouch (the landing law holds it), a landing at
    // 0.3 m/s (landing 0 of the public set) and a whole jump (push-off, the zero
    // policy's flight, the landing law), each for at most `seconds`
    let ground = vec![
        measure_ground(
            &robot,
            JUMP,
            &mut CompliantLanding::default(),
            seconds,
            "standing (landing law)",
        )?,
        measure_ground(
            &robot,
            LANDING,
            &mut CompliantLanding::default(),
            seconds,
            "landing (landing law)",
        )?,
        measure_ground(
            &robot,
            JUMP,
            &mut ZeroPolicy::new(&robot),
            22.0,
            "whole jump, 22 s (push-off, flight, landing)",
        )?,
    ];
    let no_proj = curve
        .iter()
        .find(|m| m.substeps == 1 && !m.momentum_projection)
        .map_or(f64::NAN, |m| m.angular_momentum_drift);
    let report = Report {
        machine: format!(
            "{} cores available, one used",
            std::thread::available_parallelism().map_or(1, |n| n.get())
        ),
        threads: 1,
        steps_per_s: fast.steps_per_s,
        us_per_step: fast.us_per_step,
        max_attitude_error_deg: fast.max_attitude_error_deg,
        steps_per_s_no_self_collision: off.steps_per_s,
        us_per_step_no_self_collision: off.us_per_step,
        accurate_steps_per_s: accurate.steps_per_s,
        accurate_max_attitude_error_deg: accurate.max_attitude_error_deg,
        momentum_drift_no_projection: no_proj,
        curve,
        drift,
        ground,
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{:<40} {:>10} {:>9} {:>11} {:>10} {:>10}",
            "configuration", "steps/s", "us/step", "error deg", "L drift", "contacts"
        );
        for m in [&fast, &off, &accurate]
            .into_iter()
            .chain(report.curve.iter())
            .chain(report.drift.iter())
        {
            println!(
                "{:<40} {:>10.0} {:>9.1} {:>11.3} {:>10.2e} {:>10}",
                m.label,
                m.steps_per_s,
                m.us_per_step,
                m.max_attitude_error_deg,
                m.angular_momentum_drift,
                m.self_collision_steps
            );
        }
        println!(
            "{:<46} {:>10} {:>9} {:>16}",
            "on the ground (fast)", "steps/s", "us/step", "steps on ground"
        );
        for m in &report.ground {
            println!(
                "{:<46} {:>10.0} {:>9.1} {:>15.0}%",
                m.label,
                m.steps_per_s,
                m.us_per_step,
                m.on_ground_share * 100.0
            );
        }
    }
    Ok(())
}

/// One rollout measurement of `bench --training`.
#[derive(Serialize)]
struct RolloutMeasure {
    threads: usize,
    /// Control steps per wall second over the measured rollouts.
    steps_per_s: f64,
    /// Policy decisions (PPO transitions) per wall second.
    decisions_per_s: f64,
    /// Share of the workers' time spent stepping physics.
    physics_share: f64,
    /// Share spent in inference.
    inference_share: f64,
    /// Wall seconds of one PPO update of the batch on this many threads.
    update_s: f64,
    /// Share of a whole training cycle (rollout then update) spent stepping physics.
    physics_share_of_cycle: f64,
}

#[derive(Serialize)]
struct TrainingReport {
    machine: String,
    config: String,
    batch_steps: usize,
    decimation: usize,
    updates: usize,
    /// The rollouts' random streams: `environment` or `worker`.
    streams: String,
    runs: Vec<RolloutMeasure>,
    /// Rollout throughput of the most threads over one thread's.
    speedup: f64,
}

/// `astrodog bench --training CONFIG`: rollout throughput and PPO update time of a
/// training config on 1 thread and on every core, with a freshly initialised policy.
pub fn training(
    robot: Robot,
    config: &std::path::Path,
    updates: usize,
    streams: Option<astrodog_train::Streams>,
    json: bool,
) -> Result<()> {
    use astrodog_ppo::Ppo;
    use astrodog_train::{rollout, TrainConfig};
    anyhow::ensure!(
        (1..=100).contains(&updates),
        "--updates must be in [1, 100]"
    );
    let mut loaded = TrainConfig::load(config)?;
    if let Some(s) = streams {
        loaded.config.run.streams = s;
    }
    // the recipe's cost at its full weights, not at its first updates' ramped ones
    loaded.config.reward = loaded.config.reward.at_training_step(u64::MAX);
    let cfg = &loaded.config;
    let obs_dim = cfg.task.observation().len();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut runs = Vec::new();
    let mut counts = vec![1usize];
    if cores > 1 {
        counts.push(cores);
    }
    for threads in counts {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let mut ppo = Ppo::new(
            obs_dim,
            astrodog_sim::NUM_JOINTS,
            cfg.ppo.clone(),
            cfg.run.seed,
        )?;
        let (mut wall, mut physics, mut inference, mut update) = (0.0, 0.0, 0.0, 0.0);
        for u in 0..updates {
            let (batch, stats) =
                rollout::collect(&ppo, &robot, &loaded.scenario, cfg, u as u64, &pool)?;
            wall += stats.wall_s;
            physics += stats.physics_s;
            inference += stats.inference_s;
            let t = Instant::now();
            pool.install(|| ppo.update(&batch, 0.0))?;
            update += t.elapsed().as_secs_f64();
        }
        let worker_s = wall * threads as f64;
        let steps = (cfg.run.batch_steps * updates) as f64;
        runs.push(RolloutMeasure {
            threads,
            steps_per_s: steps / wall,
            decisions_per_s: steps / cfg.task.decimation as f64 / wall,
            physics_share: physics / worker_s,
            inference_share: inference / worker_s,
            update_s: update / updates as f64,
            physics_share_of_cycle: physics / threads as f64 / (wall + update),
        });
    }
    let speedup = runs.last().map_or(1.0, |r| r.steps_per_s) / runs[0].steps_per_s;
    let report = TrainingReport {
        machine: format!("{cores} cores available"),
        config: config.display().to_string(),
        batch_steps: cfg.run.batch_steps,
        decimation: cfg.task.decimation,
        updates,
        streams: format!("{:?}", cfg.run.streams).to_lowercase(),
        runs,
        speedup,
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} ({} control steps per batch, decimation {}, {} updates, {} streams, {})",
            report.config,
            report.batch_steps,
            report.decimation,
            updates,
            report.streams,
            report.machine
        );
        println!(
            "{:>7} {:>12} {:>12} {:>9} {:>10} {:>10} {:>13}",
            "threads",
            "steps/s",
            "decisions/s",
            "physics",
            "inference",
            "update s",
            "physics/cycle"
        );
        for r in &report.runs {
            println!(
                "{:>7} {:>12.0} {:>12.0} {:>8.0}% {:>9.1}% {:>10.3} {:>12.0}%",
                r.threads,
                r.steps_per_s,
                r.decisions_per_s,
                r.physics_share * 100.0,
                r.inference_share * 100.0,
                r.update_s,
                r.physics_share_of_cycle * 100.0
            );
        }
        println!(
            "rollout speed-up, {cores} threads over 1: {:.2}x",
            report.speedup
        );
    }
    Ok(())
}
