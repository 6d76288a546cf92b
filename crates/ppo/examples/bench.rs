//! Speed of astrodog-ppo on the seed's sizes: one update of a 48,000-step batch on 1 and 2
//! threads, and batched inference for 1 and 64 observations.
//!
//! `cargo run --release -p astrodog-ppo --example bench [-- --updates N] [--threads N]`

use std::time::Instant;

use astrodog_ppo::{Policy, Ppo, PpoConfig, Rollout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OBS: usize = 27;
const ACT: usize = 12;

fn rollout(ppo: &Ppo, envs: usize, steps: usize, rng: &mut ChaCha8Rng) -> Rollout {
    let mut r = Rollout::zeroed(envs, steps, OBS, ACT);
    for t in 0..steps {
        let obs: Vec<f32> = (0..envs * OBS)
            .map(|_| rng.random_range(-3.0..3.0))
            .collect();
        let (a, lp, v) = ppo.act(&obs, envs, rng).expect("act");
        let i = t * envs;
        r.obs[i * OBS..(i + envs) * OBS].copy_from_slice(&obs);
        r.actions[i * ACT..(i + envs) * ACT].copy_from_slice(&a);
        r.log_probs[i..i + envs].copy_from_slice(&lp);
        r.values[i..i + envs].copy_from_slice(&v);
        for e in 0..envs {
            r.rewards[i + e] = rng.random_range(0.0..1.0);
            r.dones[i + e] = t + 1 == steps;
        }
    }
    r
}

/// CPU seconds this process has used (user + system), from /proc (Linux; 100 ticks a second).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after_name = stat.rsplit(')').next().unwrap_or("");
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let tick = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (tick(11) + tick(12)) / 100.0
}

/// Wall and CPU seconds per update.
fn time_updates(threads: usize, updates: usize, batch: &Rollout) -> (f64, f64) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut ppo = Ppo::new(OBS, ACT, PpoConfig::default(), 1).expect("ppo");
        ppo.update(batch, 0.0).expect("warm-up update");
        let (start, cpu) = (Instant::now(), cpu_seconds());
        for _ in 0..updates {
            ppo.update(batch, 0.0).expect("update");
        }
        let n = updates as f64;
        (start.elapsed().as_secs_f64() / n, (cpu_seconds() - cpu) / n)
    })
}

fn time_inference(ppo: &Ppo, policy: &Policy, n: usize, rng: &mut ChaCha8Rng) -> (f64, f64) {
    let obs: Vec<f32> = (0..n * OBS).map(|_| rng.random_range(-3.0..3.0)).collect();
    let iters = (200_000 / n).max(2_000);
    let mut sink = 0.0f32;
    let start = Instant::now();
    for _ in 0..iters {
        let (a, lp, v) = ppo.act(&obs, n, rng).expect("act");
        sink += a[0] + lp[0] + v[0];
    }
    let act_us = start.elapsed().as_secs_f64() * 1e6 / iters as f64;
    let start = Instant::now();
    for _ in 0..iters {
        sink += policy.act_mean(&obs, n).expect("act_mean")[0];
    }
    let mean_us = start.elapsed().as_secs_f64() * 1e6 / iters as f64;
    std::hint::black_box(sink);
    (act_us, mean_us)
}

fn arg(name: &str) -> Option<usize> {
    std::env::args()
        .skip_while(|a| a != name)
        .nth(1)
        .and_then(|s| s.parse().ok())
}

fn main() {
    let updates = arg("--updates").unwrap_or(3);
    // --threads N: only the update on N threads (for profiling).
    let only = arg("--threads");
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let ppo = Ppo::new(OBS, ACT, PpoConfig::default(), 1).expect("ppo");
    let batch = rollout(&ppo, 64, 750, &mut rng);
    let cfg = PpoConfig::default();
    println!(
        "update of {} steps, {} epochs x minibatches of {} (actor {:?}, critic {:?}), mean of {updates}:",
        batch.len(),
        cfg.epochs,
        cfg.minibatch_size,
        cfg.actor_hidden,
        cfg.critic_hidden
    );
    if let Some(threads) = only {
        let (t, cpu) = time_updates(threads, updates, &batch);
        println!("  {threads} thread(s): {t:.3} s wall, {cpu:.3} s cpu");
        return;
    }
    // CPU time shows the work itself; wall time also the machine's other load.
    let (t1, c1) = time_updates(1, updates, &batch);
    println!("  1 thread : {t1:.3} s wall, {c1:.3} s cpu");
    let (t2, c2) = time_updates(2, updates, &batch);
    println!(
        "  2 threads: {t2:.3} s wall, {c2:.3} s cpu  (wall speed-up {:.2})",
        t1 / t2
    );

    let dir = std::env::temp_dir().join(format!("astrodog-ppo-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("policy.safetensors");
    ppo.export_policy(&path, &Default::default())
        .expect("export");
    let policy = Policy::load(&path).expect("load");
    let _ = std::fs::remove_dir_all(&dir);
    println!("inference on the calling thread (us per call):");
    for n in [1, 64] {
        let (act, mean) = time_inference(&ppo, &policy, n, &mut rng);
        println!("  {n:>2} obs: Ppo::act (sample + value) {act:8.1}   Policy::act_mean {mean:8.1}");
    }
}
