//! How far random actions turn the trunk, by decision rate: the measurement behind the
//! policies' decimation (README, "What it took").
//!
//! `cargo run --release -p astrodog-train --example exploration [CONFIG]` (default
//! policies/pitch.train.toml): from the config's task with a level start, 20 episodes
//! per row of actions drawn uniformly with the given standard deviation (clipped to
//! [-1, 1] like a policy's) and held for `decimation` control steps; prints the rms of
//! the final attitude per axis.

use std::path::PathBuf;

use astrodog_env::{MdpEnv, RewardConfig};
use astrodog_sim::{Robot, NUM_JOINTS};
use astrodog_train::TrainConfig;
use rand::{Rng, SeedableRng};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("policies/pitch.train.toml"), PathBuf::from);
    let loaded = TrainConfig::load(&path)?;
    let robot = Robot::a1();
    println!(
        "{}: rms final attitude over 20 episodes of random actions",
        path.display()
    );
    for decimation in [1usize, 4, 8, 24, 48] {
        for std in [0.3f64, 0.6, 1.0] {
            let mut task = loaded.config.task.clone();
            task.decimation = decimation;
            task.initial_attitude_deg = Default::default();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let mut finals = Vec::new();
            for _ in 0..20 {
                let mut env = MdpEnv::new(
                    &robot,
                    &loaded.scenario,
                    &task,
                    &RewardConfig::default(),
                    &mut rng,
                )?;
                loop {
                    // uniform on [-a, a] has standard deviation a / sqrt(3)
                    let a: Vec<f32> = (0..NUM_JOINTS)
                        .map(|_| ((rng.random::<f64>() * 2.0 - 1.0) * std * 3f64.sqrt()) as f32)
                        .collect();
                    if env.step(&a).done {
                        break;
                    }
                }
                finals.push(env.attitude_error_deg());
            }
            let rms = |k: usize| {
                (finals.iter().map(|e| e[k] * e[k]).sum::<f64>() / finals.len() as f64).sqrt()
            };
            println!(
                "decimation {decimation:>2}, std {std:.1}: roll {:5.1}  pitch {:5.1}  yaw {:5.1} deg",
                rms(0),
                rms(1),
                rms(2)
            );
        }
    }
    Ok(())
}
