//! Behaviour of the PPO learner: advantages, loss, clipping, normalisation, Adam,
//! determinism, checkpoints, policy files and a small learning task.

use std::collections::BTreeMap;
use std::path::Path;

use astrodog_ppo::{
    clip_grad_norm, gae, Adam, LrSchedule, ObsNormalizer, Policy, Ppo, PpoConfig, PpoError,
    Rollout, StepRecord,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OBS: usize = 5;
const ACT: usize = 3;

/// A small config so tests run in moments.
fn small() -> PpoConfig {
    PpoConfig {
        epochs: 2,
        minibatch_size: 64,
        actor_hidden: vec![16, 16],
        critic_hidden: vec![16],
        ..PpoConfig::default()
    }
}

/// A rollout collected by `ppo` on random observations and rewards, episodes of 30 steps
/// cut by a time limit (bootstrapped with the critic).
fn collect(ppo: &Ppo, envs: usize, steps: usize, seed: u64) -> Rollout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut r = Rollout::new(envs, steps, OBS, ACT);
    for t in 0..steps {
        let obs: Vec<f32> = (0..envs * OBS)
            .map(|_| rng.random_range(-4.0..6.0))
            .collect();
        let (actions, log_probs, values) = ppo.act(&obs, envs, &mut rng).unwrap();
        let rewards: Vec<f32> = (0..envs)
            .map(|e| actions[e * ACT] - 0.1 * e as f32)
            .collect();
        let dones: Vec<bool> = (0..envs).map(|e| (t + e) % 30 == 29).collect();
        let next: Vec<f32> = (0..envs * OBS)
            .map(|_| rng.random_range(-4.0..6.0))
            .collect();
        let next_v = ppo.values(&next, envs).unwrap();
        let bootstrap: Vec<f32> = (0..envs)
            .map(|e| if dones[e] { next_v[e] } else { 0.0 })
            .collect();
        r.push_step(StepRecord {
            obs: &obs,
            actions: &actions,
            log_probs: &log_probs,
            values: &values,
            rewards: &rewards,
            dones: &dones,
            bootstrap: &bootstrap,
        })
        .unwrap();
    }
    let last: Vec<f32> = (0..envs * OBS)
        .map(|_| rng.random_range(-4.0..6.0))
        .collect();
    r.last_values = ppo.values(&last, envs).unwrap();
    r
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

// ---------------------------------------------------------------- config

#[test]
fn defaults_are_the_seed_values() {
    let c = PpoConfig::default();
    assert_eq!(c.learning_rate, 3e-4);
    assert_eq!(c.lr_schedule, LrSchedule::Constant);
    assert_eq!((c.gamma, c.gae_lambda, c.clip_range), (0.999, 0.95, 0.2));
    assert_eq!((c.epochs, c.minibatch_size), (5, 12_000));
    assert_eq!(
        (c.max_grad_norm, c.entropy_coef, c.value_coef),
        (1.0, 0.02, 0.5)
    );
    assert_eq!(c.value_clip, Some(0.2));
    assert!(c.normalize_observations && c.normalize_advantages && c.clip_actions);
    assert_eq!(c.log_std_init, -0.5);
    assert_eq!(c.actor_hidden, vec![128, 128, 128]);
    assert_eq!(c.critic_hidden, vec![128, 128]);
    c.validate().unwrap();
}

#[test]
fn toml_config_reads_partial_sections_and_refuses_unknown_fields() {
    let c: PpoConfig =
        toml::from_str("learning_rate = 1e-3\nlr_schedule = \"linear\"\nvalue_clip = false\n")
            .unwrap();
    assert_eq!(c.learning_rate, 1e-3);
    assert_eq!(c.lr_schedule, LrSchedule::Linear);
    assert_eq!(c.value_clip, None);
    assert_eq!(c.gamma, 0.999, "unset fields keep the defaults");
    let c: PpoConfig = toml::from_str("value_clip = 0.5").unwrap();
    assert_eq!(c.value_clip, Some(0.5));
    assert!(toml::from_str::<PpoConfig>("learning_rat = 1e-3").is_err());
    assert!(toml::from_str::<PpoConfig>("value_clip = true").is_err());
    let round: PpoConfig =
        toml::from_str(&toml::to_string(&PpoConfig::default()).unwrap()).unwrap();
    assert_eq!(round, PpoConfig::default());
}

#[test]
fn invalid_configs_are_refused() {
    let bad: Vec<(&str, PpoConfig)> = vec![
        (
            "learning_rate",
            PpoConfig {
                learning_rate: f64::NAN,
                ..small()
            },
        ),
        (
            "learning_rate",
            PpoConfig {
                learning_rate: 0.0,
                ..small()
            },
        ),
        (
            "gamma",
            PpoConfig {
                gamma: 1.5,
                ..small()
            },
        ),
        (
            "gamma",
            PpoConfig {
                gamma: 0.0,
                ..small()
            },
        ),
        (
            "gae_lambda",
            PpoConfig {
                gae_lambda: -0.1,
                ..small()
            },
        ),
        (
            "clip_range",
            PpoConfig {
                clip_range: 0.0,
                ..small()
            },
        ),
        (
            "epochs",
            PpoConfig {
                epochs: 0,
                ..small()
            },
        ),
        (
            "minibatch_size",
            PpoConfig {
                minibatch_size: 0,
                ..small()
            },
        ),
        (
            "max_grad_norm",
            PpoConfig {
                max_grad_norm: f64::INFINITY,
                ..small()
            },
        ),
        (
            "entropy_coef",
            PpoConfig {
                entropy_coef: -1.0,
                ..small()
            },
        ),
        (
            "value_clip",
            PpoConfig {
                value_clip: Some(-0.2),
                ..small()
            },
        ),
        (
            "actor_hidden",
            PpoConfig {
                actor_hidden: vec![],
                ..small()
            },
        ),
        (
            "critic_hidden",
            PpoConfig {
                critic_hidden: vec![64, 0],
                ..small()
            },
        ),
    ];
    for (field, cfg) in bad {
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains(field), "{field}: {err}");
        assert!(!err.contains('\n'));
        assert!(Ppo::new(OBS, ACT, cfg, 0).is_err());
    }
}

#[test]
fn linear_schedule_decays_to_zero() {
    let c = PpoConfig {
        lr_schedule: LrSchedule::Linear,
        ..small()
    };
    assert_eq!(c.learning_rate_at(0.0), 3e-4);
    assert!((c.learning_rate_at(0.25) - 2.25e-4).abs() < 1e-12);
    assert_eq!(c.learning_rate_at(1.0), 0.0);
    assert_eq!(small().learning_rate_at(0.9), 3e-4);
}

// ---------------------------------------------------------------- advantages

#[test]
fn gae_matches_a_hand_computation_with_terminal_and_truncated_ends() {
    // Two envs, three steps, time-major (index t * 2 + e).
    // env 0: the episode is cut by the time limit after t = 1 (bootstrap 4.0).
    // env 1: the episode terminates after t = 2 (bootstrap 0; last value ignored).
    let mut r = Rollout::zeroed(2, 3, 1, 1);
    r.rewards = vec![1.0, 0.0, 2.0, 0.0, 3.0, 1.0];
    r.values = vec![0.5, 0.0, 1.0, 0.0, 1.5, 0.0];
    r.dones = vec![false, false, true, false, false, true];
    r.bootstrap = vec![0.0, 0.0, 4.0, 0.0, 0.0, 0.0];
    r.last_values = vec![2.0, 5.0];
    let (gamma, lambda) = (0.9, 0.8);
    let (adv, ret) = gae(&r, gamma, lambda);
    // env 0: t2: 3 + 0.9*2.0 - 1.5 = 3.3; t1: 2 + 0.9*4.0 - 1.0 = 4.6 (no carry);
    //        t0: 1 + 0.9*1.0 - 0.5 + 0.9*0.8*4.6 = 4.712
    // env 1: t2: 1; t1: 0 + 0.72*1 = 0.72; t0: 0.72*0.72 = 0.5184
    let want = [4.712, 0.5184, 4.6, 0.72, 3.3, 1.0];
    for (i, (a, w)) in adv.iter().zip(want).enumerate() {
        assert!((*a as f64 - w).abs() < 1e-5, "advantage {i}: {a} vs {w}");
        assert!((ret[i] - (a + r.values[i])).abs() < 1e-6, "return {i}");
    }
}

// ---------------------------------------------------------------- loss and gradient

#[test]
fn an_update_lowers_the_loss_on_a_fixed_batch() {
    let cfg = PpoConfig {
        normalize_observations: false,
        epochs: 4,
        learning_rate: 1e-3,
        ..small()
    };
    let mut ppo = Ppo::new(OBS, ACT, cfg, 11).unwrap();
    let batch = collect(&ppo, 8, 64, 1);
    let before = ppo.evaluate(&batch).unwrap();
    let stats = ppo.update(&batch, 0.0).unwrap();
    let after = ppo.evaluate(&batch).unwrap();
    assert!(
        after.loss < before.loss,
        "loss {} -> {}",
        before.loss,
        after.loss
    );
    assert!(after.value_loss < before.value_loss);
    assert!(stats.approx_kl > 0.0 && stats.approx_kl.is_finite());
    assert!(stats.grad_norm > 0.0 && stats.seconds > 0.0);
    assert_eq!(stats.learning_rate, 1e-3);
    assert_eq!(ppo.updates(), 1);
}

#[test]
fn the_first_minibatch_sees_a_ratio_of_one() {
    let ppo = Ppo::new(
        OBS,
        ACT,
        PpoConfig {
            normalize_observations: false,
            ..small()
        },
        2,
    )
    .unwrap();
    let batch = collect(&ppo, 4, 32, 2);
    let e = ppo.evaluate(&batch).unwrap();
    assert!(e.approx_kl.abs() < 1e-9, "kl {}", e.approx_kl);
    assert_eq!(e.clip_fraction, 0.0);
}

/// One-step episodes with zero values, so each advantage is its reward.
fn bandit_batch(ppo: &Ppo, reward: f32, log_prob_shift: f32) -> Rollout {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 16;
    let mut r = Rollout::zeroed(n, 1, OBS, ACT);
    r.obs = (0..n * OBS).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (a, lp, _) = ppo.act(&r.obs, n, &mut rng).unwrap();
    r.actions = a;
    r.log_probs = lp.iter().map(|l| l + log_prob_shift).collect();
    r.rewards = vec![reward; n];
    r.dones = vec![true; n];
    r
}

#[test]
fn the_clipped_objective_gives_no_gradient_outside_the_clip_range() {
    let cfg = PpoConfig {
        value_coef: 0.0,
        entropy_coef: 0.0,
        normalize_advantages: false,
        normalize_observations: false,
        ..small()
    };
    let ppo = Ppo::new(OBS, ACT, cfg, 3).unwrap();
    let norm = |g: &[f32]| g.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    // ratio = e > 1 + eps with A > 0, and ratio = 1/e < 1 - eps with A < 0: clipped.
    for (reward, shift) in [(1.0, -1.0), (-1.0, 1.0)] {
        let e = ppo.evaluate(&bandit_batch(&ppo, reward, shift)).unwrap();
        assert_eq!(e.clip_fraction, 1.0);
        assert_eq!(norm(&e.gradient), 0.0, "A = {reward}, ratio e^{}", -shift);
    }
    // Inside the range, and on the unclipped side (ratio > 1 + eps with A < 0): gradient.
    for (reward, shift) in [(1.0, 0.0), (-1.0, -1.0)] {
        let e = ppo.evaluate(&bandit_batch(&ppo, reward, shift)).unwrap();
        assert!(norm(&e.gradient) > 1e-6, "A = {reward}, shift {shift}");
    }
}

#[test]
fn gradient_clipping_bounds_the_global_norm() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut g: Vec<f32> = (0..1000).map(|_| rng.random_range(-50.0..50.0)).collect();
    let before = clip_grad_norm(&mut g, 1.0);
    let after = g.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    assert!(before > 100.0);
    assert!(after <= 1.0, "norm after clipping {after}");
    assert!(after > 0.999);
    // Below the limit nothing changes.
    let mut small_g = vec![0.1f32, -0.2];
    clip_grad_norm(&mut small_g, 1.0);
    assert_eq!(small_g, vec![0.1, -0.2]);
    // On a real PPO gradient with huge rewards.
    let ppo = Ppo::new(OBS, ACT, small(), 4).unwrap();
    let mut batch = collect(&ppo, 4, 32, 4);
    batch.rewards.iter_mut().for_each(|r| *r *= 1e4);
    let mut e = ppo.evaluate(&batch).unwrap();
    let before = clip_grad_norm(&mut e.gradient, 1.0);
    let after = e
        .gradient
        .iter()
        .map(|x| (*x as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(before > 10.0 && after <= 1.0, "{before} -> {after}");
}

#[test]
fn adam_equals_candle_adamw_without_weight_decay_bit_for_bit() {
    use candle_core::{Device, Tensor, Var};
    use candle_nn::{AdamW, Optimizer, ParamsAdamW};
    let n = 257;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let init: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let var = Var::from_slice(&init, n, &Device::Cpu).unwrap();
    let lr = 3e-4;
    let mut theirs = AdamW::new(
        vec![var.clone()],
        ParamsAdamW {
            lr,
            weight_decay: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    let mut ours = Adam::new(n);
    let mut params = init.clone();
    for _ in 0..6 {
        let g: Vec<f32> = (0..n).map(|_| rng.random_range(-3.0..3.0)).collect();
        // d/dvar sum(var * g) = g
        let gt = Tensor::from_slice(&g, n, &Device::Cpu).unwrap();
        let grads = (var.as_tensor() * &gt)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        theirs.step(&grads).unwrap();
        ours.step(&mut params, &g, lr);
    }
    assert_eq!(
        bits(&params),
        bits(&var.as_tensor().to_vec1::<f32>().unwrap())
    );
    assert_eq!(ours.steps(), 6);
}

// ---------------------------------------------------------------- observation normaliser

#[test]
fn observation_normaliser_tracks_mean_and_variance() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let dim = 3;
    let data: Vec<f32> = (0..3000 * dim)
        .map(|i| rng.random_range(-1.0..1.0) * (1 + i % dim) as f32 * 2.0 + (i % dim) as f32 * 10.0)
        .collect();
    let mut norm = ObsNormalizer::new(dim);
    // Two batches merged equal the statistics of all the data.
    norm.update(&data[..1000 * dim]);
    norm.update(&data[1000 * dim..]);
    for j in 0..dim {
        let col: Vec<f64> = data
            .iter()
            .skip(j)
            .step_by(dim)
            .map(|&x| x as f64)
            .collect();
        let mean = col.iter().sum::<f64>() / col.len() as f64;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
        assert!(
            (norm.mean()[j] - mean).abs() < 1e-5 * (1.0 + mean.abs()),
            "mean {j}"
        );
        assert!((norm.var()[j] - var).abs() < 1e-5 * var, "var {j}");
    }
    assert!((norm.count() - 3000.0).abs() < 1e-3);
    // Normalised data has mean 0 and variance 1; outliers are clipped to 10 deviations.
    let y = norm.normalize(&data);
    for j in 0..dim {
        let col: Vec<f64> = y.iter().skip(j).step_by(dim).map(|&x| x as f64).collect();
        let mean = col.iter().sum::<f64>() / col.len() as f64;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
        assert!(
            mean.abs() < 1e-4 && (var - 1.0).abs() < 1e-3,
            "col {j}: {mean} {var}"
        );
    }
    assert_eq!(norm.normalize(&[1e9, -1e9, 0.0])[..2], [10.0, -10.0]);
}

#[test]
fn the_normaliser_is_updated_by_update_and_only_when_enabled() {
    let mut on = Ppo::new(OBS, ACT, small(), 1).unwrap();
    let batch = collect(&on, 4, 32, 1);
    on.update(&batch, 0.0).unwrap();
    assert!((on.normalizer().count() - 128.0).abs() < 1e-3);
    assert!(
        on.normalizer().mean()[0] > 0.5,
        "obs are drawn from [-4, 6)"
    );
    let mut off = Ppo::new(
        OBS,
        ACT,
        PpoConfig {
            normalize_observations: false,
            ..small()
        },
        1,
    )
    .unwrap();
    off.update(&batch, 0.0).unwrap();
    assert_eq!(off.normalizer().mean(), &[0.0; OBS]);
}

// ---------------------------------------------------------------- acting

#[test]
fn env_actions_are_clipped_but_the_raw_sample_is_kept() {
    let ppo = Ppo::new(
        OBS,
        ACT,
        PpoConfig {
            log_std_init: 1.5,
            ..small()
        },
        1,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let obs = vec![0.5; 64 * OBS];
    let (raw, _, _) = ppo.act(&obs, 64, &mut rng).unwrap();
    assert!(
        raw.iter().any(|a| a.abs() > 1.0),
        "std e^1.5 must leave [-1, 1]"
    );
    let sent = ppo.env_actions(&raw);
    assert!(sent.iter().all(|a| (-1.0..=1.0).contains(a)));
    let unclipped = Ppo::new(
        OBS,
        ACT,
        PpoConfig {
            clip_actions: false,
            ..small()
        },
        1,
    )
    .unwrap();
    assert_eq!(unclipped.env_actions(&raw), raw);
}

#[test]
fn bad_input_is_refused_with_an_error() {
    let mut ppo = Ppo::new(OBS, ACT, small(), 1).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    assert!(matches!(
        ppo.act(&[0.0; 7], 2, &mut rng),
        Err(PpoError::Length { .. })
    ));
    assert!(ppo.values(&[f32::NAN; OBS], 1).is_err());
    let mut batch = collect(&ppo, 2, 8, 1);
    assert!(ppo.update(&batch, 1.5).is_err(), "progress outside [0, 1]");
    batch.rewards[3] = f32::INFINITY;
    let err = ppo.update(&batch, 0.0).unwrap_err().to_string();
    assert!(err.contains("rewards"), "{err}");
    batch.rewards.pop();
    assert!(matches!(
        ppo.update(&batch, 0.0),
        Err(PpoError::Length { .. })
    ));
    assert_eq!(ppo.updates(), 0);
    assert!(Ppo::new(0, ACT, small(), 1).is_err());
    // A rollout pushed only half full is refused; one pushed past its steps too.
    let full = collect(&ppo, 2, 8, 1);
    let mut half = Rollout::new(2, 8, OBS, ACT);
    fn step(r: &Rollout, t: usize) -> StepRecord<'_> {
        StepRecord {
            obs: &r.obs[t * 2 * OBS..(t + 1) * 2 * OBS],
            actions: &r.actions[t * 2 * ACT..(t + 1) * 2 * ACT],
            log_probs: &r.log_probs[t * 2..(t + 1) * 2],
            values: &r.values[t * 2..(t + 1) * 2],
            rewards: &r.rewards[t * 2..(t + 1) * 2],
            dones: &r.dones[t * 2..(t + 1) * 2],
            bootstrap: &r.bootstrap[t * 2..(t + 1) * 2],
        }
    }
    for t in 0..4 {
        half.push_step(step(&full, t)).unwrap();
    }
    half.last_values = full.last_values.clone();
    assert_refused(ppo.update(&half, 0.0), "expected 80 values, got 40");
    for t in 4..8 {
        half.push_step(step(&full, t)).unwrap();
    }
    assert_eq!(half, full);
    assert_refused(half.push_step(step(&full, 0)), "already holds its 8 steps");
    // Rewards so large that the gradient overflows: refused, and the learner is unchanged.
    let mut huge = collect(&ppo, 2, 8, 1);
    huge.rewards.iter_mut().for_each(|r| *r = 3e38);
    let params = ppo.model().params().to_vec();
    let norm = ppo.normalizer().clone();
    let err = ppo.update(&huge, 0.0).unwrap_err().to_string();
    assert!(err.contains("non-finite"), "{err}");
    assert_eq!(bits(ppo.model().params()), bits(&params));
    assert_eq!(ppo.normalizer(), &norm);
}

// ---------------------------------------------------------------- determinism

#[test]
fn same_seed_same_results_bit_for_bit_on_any_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            // minibatches of 2,500 rows: several chunks each, spread over the threads
            let cfg = PpoConfig {
                minibatch_size: 2500,
                ..small()
            };
            let mut ppo = Ppo::new(OBS, ACT, cfg, 42).unwrap();
            let mut stats = Vec::new();
            for k in 0..2 {
                let batch = collect(&ppo, 50, 100, k);
                stats.push(ppo.update(&batch, 0.5).unwrap());
            }
            (ppo.model().params().to_vec(), stats)
        })
    };
    let (a, sa) = run(1);
    let (b, sb) = run(1);
    let (c, sc) = run(2);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(bits(&a), bits(&c), "1 vs 2 threads");
    for s in [&sb, &sc] {
        for (x, y) in sa.iter().zip(s.iter()) {
            assert_eq!(
                (x.policy_loss, x.value_loss, x.approx_kl),
                (y.policy_loss, y.value_loss, y.approx_kl)
            );
        }
    }
    let other = Ppo::new(OBS, ACT, small(), 43).unwrap();
    assert_ne!(
        bits(&a[..10]),
        bits(&other.model().params()[..10]),
        "another seed"
    );
}

#[test]
fn learner_and_policy_can_be_shared_across_rollout_threads() {
    fn shareable<T: Send + Sync>() {}
    shareable::<Ppo>();
    shareable::<Policy>();
    // Acting from several rayon workers at once, each with its own RNG.
    use rayon::prelude::*;
    let ppo = Ppo::new(OBS, ACT, small(), 1).unwrap();
    let obs = vec![0.1; 2 * OBS];
    let together: Vec<_> = (0..8u64)
        .into_par_iter()
        .map(|w| ppo.act(&obs, 2, &mut ChaCha8Rng::seed_from_u64(w)).unwrap())
        .collect();
    for (w, got) in together.iter().enumerate() {
        assert_eq!(
            got,
            &ppo.act(&obs, 2, &mut ChaCha8Rng::seed_from_u64(w as u64))
                .unwrap()
        );
    }
}

#[test]
fn acting_with_the_same_rng_state_gives_the_same_actions() {
    let ppo = Ppo::new(OBS, ACT, small(), 1).unwrap();
    let obs = vec![0.3; 4 * OBS];
    let a = ppo.act(&obs, 4, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    let b = ppo.act(&obs, 4, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    assert_eq!(a, b);
    // Batched acting equals acting one observation at a time.
    let one = ppo.act_mean(&obs[..OBS], 1).unwrap();
    assert_eq!(bits(&ppo.act_mean(&obs, 4).unwrap()[..ACT]), bits(&one));
}

// ---------------------------------------------------------------- checkpoints

#[test]
fn a_reloaded_checkpoint_continues_bit_identically() {
    let dir = tempdir();
    let path = dir.path().join("ckpt.safetensors");
    let cfg = PpoConfig {
        lr_schedule: LrSchedule::Linear,
        ..small()
    };
    let mut a = Ppo::new(OBS, ACT, cfg.clone(), 7).unwrap();
    a.update(&collect(&a, 4, 40, 0), 0.1).unwrap();
    let extra = serde_json::json!({"env_steps": 160, "rng": [1, 2, 3]});
    a.save_checkpoint(&path, &extra).unwrap();
    let (mut b, got_extra) = Ppo::load_checkpoint(&path, &cfg).unwrap();
    assert_eq!(got_extra, extra);
    assert_eq!(b.updates(), 1);
    for k in 1..3 {
        let ra = collect(&a, 4, 40, k);
        let rb = collect(&b, 4, 40, k);
        assert_eq!(ra, rb, "same policy, same rollout");
        let sa = a.update(&ra, 0.1 * k as f64).unwrap();
        let sb = b.update(&rb, 0.1 * k as f64).unwrap();
        assert_eq!(
            (sa.policy_loss, sa.approx_kl),
            (sb.policy_loss, sb.approx_kl)
        );
    }
    assert_eq!(bits(a.model().params()), bits(b.model().params()));
    assert_eq!(a.normalizer(), b.normalizer());
    // Writing leaves no temporary file behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

fn assert_refused(result: Result<impl std::fmt::Debug, PpoError>, needle: &str) {
    let err = result.expect_err("must be refused").to_string();
    assert!(err.contains(needle), "error {err:?} lacks {needle:?}");
    assert!(!err.contains('\n'), "one line: {err:?}");
}

#[test]
fn damaged_and_foreign_checkpoints_are_refused() {
    let dir = tempdir();
    let path = dir.path().join("ckpt.safetensors");
    let cfg = small();
    let ppo = Ppo::new(OBS, ACT, cfg.clone(), 7).unwrap();
    ppo.save_checkpoint(&path, &serde_json::Value::Null)
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();

    let other = PpoConfig {
        gamma: 0.99,
        ..cfg.clone()
    };
    assert_refused(Ppo::load_checkpoint(&path, &other), "gamma: 0.999 -> 0.99");
    assert_refused(Ppo::load_checkpoint(&path, &other), "another [ppo] config");

    let damaged = dir.path().join("damaged.safetensors");
    let mut flipped = bytes.clone();
    let at = flipped.len() - 10;
    flipped[at] ^= 0x40;
    std::fs::write(&damaged, &flipped).unwrap();
    assert_refused(Ppo::load_checkpoint(&damaged, &cfg), "checksum mismatch");

    std::fs::write(&damaged, &bytes[..bytes.len() - 100]).unwrap();
    assert_refused(Ppo::load_checkpoint(&damaged, &cfg), "damaged or truncated");
    std::fs::write(&damaged, &bytes[..5]).unwrap();
    assert_refused(Ppo::load_checkpoint(&damaged, &cfg), "damaged or truncated");
    std::fs::write(&damaged, b"not a checkpoint at all, just some text").unwrap();
    assert_refused(Ppo::load_checkpoint(&damaged, &cfg), "damaged or truncated");

    let policy = dir.path().join("policy.safetensors");
    ppo.export_policy(&policy, &BTreeMap::new()).unwrap();
    assert_refused(
        Ppo::load_checkpoint(&policy, &cfg),
        "expected astrodog-ppo-checkpoint/1",
    );
    assert_refused(
        Ppo::load_checkpoint(&dir.path().join("missing"), &cfg),
        "missing",
    );
}

// ---------------------------------------------------------------- policy files

fn policy_metadata() -> BTreeMap<String, String> {
    BTreeMap::from([
        (
            "observation".to_string(),
            "q(12), qdot(12), roll pitch yaw(3)".to_string(),
        ),
        ("control_hz".to_string(), "240".to_string()),
    ])
}

#[test]
fn an_exported_policy_acts_exactly_as_the_learner() {
    let dir = tempdir();
    let path = dir.path().join("policy.safetensors");
    let mut ppo = Ppo::new(OBS, ACT, small(), 9).unwrap();
    ppo.update(&collect(&ppo, 4, 40, 0), 0.0).unwrap();
    ppo.export_policy(&path, &policy_metadata()).unwrap();
    let policy = Policy::load(&path).unwrap();
    assert_eq!((policy.obs_dim(), policy.act_dim()), (OBS, ACT));
    assert_eq!(policy.metadata()["control_hz"], "240");
    assert_eq!(policy.metadata()["format"], "astrodog-policy/1");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let obs: Vec<f32> = (0..10 * OBS).map(|_| rng.random_range(-5.0..5.0)).collect();
    assert_eq!(
        bits(&policy.act_mean(&obs, 10).unwrap()),
        bits(&ppo.act_mean(&obs, 10).unwrap())
    );
    let (sampled, log_probs, _) = ppo
        .act(&obs, 10, &mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    let again = policy
        .act_sample(&obs, 10, &mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    assert_eq!(bits(&sampled), bits(&again));
    assert_eq!(
        bits(&policy.log_prob(&obs, &sampled, 10).unwrap()),
        bits(&log_probs)
    );
    // Without normalisation too.
    let raw = Ppo::new(
        OBS,
        ACT,
        PpoConfig {
            normalize_observations: false,
            ..small()
        },
        9,
    )
    .unwrap();
    raw.export_policy(&path, &BTreeMap::new()).unwrap();
    let p = Policy::load(&path).unwrap();
    assert_eq!(
        bits(&p.act_mean(&obs, 10).unwrap()),
        bits(&raw.act_mean(&obs, 10).unwrap())
    );
    assert!(p.act_mean(&obs, 3).is_err(), "length mismatch");
}

#[test]
fn reserved_policy_metadata_keys_are_refused() {
    let dir = tempdir();
    let ppo = Ppo::new(OBS, ACT, small(), 9).unwrap();
    for key in ["format", "checksum", "policy.actor_layers"] {
        let meta = BTreeMap::from([(key.to_string(), "x".to_string())]);
        assert_refused(ppo.export_policy(&dir.path().join("p"), &meta), "reserved");
    }
}

/// Rewrites a safetensors file's header metadata, keeping its tensors (and so its checksum).
fn edit_header(path: &Path, edit: impl FnOnce(&mut std::collections::HashMap<String, String>)) {
    let bytes = std::fs::read(path).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta = header.metadata().clone().unwrap();
    edit(&mut meta);
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let out = safetensors::serialize(st.tensors(), Some(meta)).unwrap();
    std::fs::write(path, out).unwrap();
}

#[test]
fn damaged_or_mismatched_policy_files_are_refused() {
    let dir = tempdir();
    let path = dir.path().join("policy.safetensors");
    let ppo = Ppo::new(OBS, ACT, small(), 9).unwrap();
    ppo.export_policy(&path, &policy_metadata()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let other = dir.path().join("other.safetensors");

    assert_refused(
        Policy::load(&dir.path().join("nope.safetensors")),
        "nope.safetensors",
    );

    let mut flipped = bytes.clone();
    let at = flipped.len() - 7;
    flipped[at] ^= 1;
    std::fs::write(&other, &flipped).unwrap();
    assert_refused(Policy::load(&other), "checksum mismatch");

    std::fs::write(&other, &bytes[..bytes.len() / 2]).unwrap();
    assert_refused(Policy::load(&other), "damaged or truncated");

    // The header says 17 hidden units, the tensors hold 16.
    std::fs::write(&other, &bytes).unwrap();
    edit_header(&other, |m| {
        m.insert("policy.actor_layers".into(), "5,17,16,3".into());
    });
    assert_refused(
        Policy::load(&other),
        "tensor `actor.0.weight` has shape [16, 5], expected [17, 5]",
    );

    // A deeper network than the tensors hold.
    std::fs::write(&other, &bytes).unwrap();
    edit_header(&other, |m| {
        m.insert("policy.actor_layers".into(), "5,16,16,16,3".into());
    });
    assert_refused(Policy::load(&other), "shape");

    std::fs::write(&other, &bytes).unwrap();
    edit_header(&other, |m| {
        m.insert("format".into(), "astrodog-policy/2".into());
    });
    assert_refused(
        Policy::load(&other),
        "format \"astrodog-policy/2\", expected astrodog-policy/1",
    );

    std::fs::write(&other, &bytes).unwrap();
    edit_header(&other, |m| {
        m.remove("format");
    });
    assert_refused(Policy::load(&other), "no format");

    // A checkpoint is not a policy.
    ppo.save_checkpoint(&other, &serde_json::Value::Null)
        .unwrap();
    assert_refused(Policy::load(&other), "expected astrodog-policy/1");
}

// ---------------------------------------------------------------- learning

/// A point mass on a line: obs [x], action v, x' = x + 0.25 clip(v, -1, 1), reward -|x'|;
/// episodes of 16 steps cut by a time limit. Returns the mean return of the mean action
/// from fixed starts.
fn point_mass_return(act: impl Fn(&[f32], usize) -> Vec<f32>) -> f64 {
    let starts: Vec<f32> = (0..21).map(|i| -1.0 + 0.1 * i as f32).collect();
    let mut x = starts.clone();
    let mut total = 0.0f64;
    for _ in 0..16 {
        let a = act(&x, x.len());
        for (x, a) in x.iter_mut().zip(a) {
            *x += 0.25 * a.clamp(-1.0, 1.0);
            total -= x.abs() as f64;
        }
    }
    total / starts.len() as f64
}

#[test]
fn ppo_learns_to_move_a_point_mass_to_zero() {
    let cfg = PpoConfig {
        learning_rate: 3e-3,
        gamma: 0.95,
        epochs: 8,
        minibatch_size: 256,
        entropy_coef: 0.0,
        value_clip: None,
        log_std_init: -0.7,
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        ..PpoConfig::default()
    };
    let mut ppo = Ppo::new(1, 1, cfg, 1).unwrap();
    let before = point_mass_return(|o, n| ppo.act_mean(o, n).unwrap());
    let (envs, steps, horizon) = (32, 64, 16);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut x: Vec<f32> = (0..envs).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut age = vec![0usize; envs];
    let updates = 25;
    for u in 0..updates {
        let mut r = Rollout::zeroed(envs, steps, 1, 1);
        for t in 0..steps {
            let (a, lp, v) = ppo.act(&x, envs, &mut rng).unwrap();
            let sent = ppo.env_actions(&a);
            let i = t * envs;
            r.obs[i..i + envs].copy_from_slice(&x);
            r.actions[i..i + envs].copy_from_slice(&a);
            r.log_probs[i..i + envs].copy_from_slice(&lp);
            r.values[i..i + envs].copy_from_slice(&v);
            for e in 0..envs {
                x[e] += 0.25 * sent[e];
                r.rewards[i + e] = -x[e].abs();
                age[e] += 1;
                if age[e] == horizon {
                    r.dones[i + e] = true;
                    r.bootstrap[i + e] = ppo.values(&x[e..e + 1], 1).unwrap()[0];
                    x[e] = rng.random_range(-1.0..1.0);
                    age[e] = 0;
                }
            }
        }
        r.last_values = ppo.values(&x, envs).unwrap();
        ppo.update(&r, u as f64 / updates as f64).unwrap();
    }
    let after = point_mass_return(|o, n| ppo.act_mean(o, n).unwrap());
    eprintln!("point mass: mean return {before:.2} -> {after:.2}");
    // Standing still scores about -8.4; moving straight to zero about -1.0.
    assert!(before < -7.0, "untrained return {before}");
    assert!(after > -2.5, "return {before} -> {after}");
}

#[test]
fn a_warm_start_with_added_inputs_acts_as_the_policy_did_until_it_learns() {
    let dir = tempdir();
    let path = dir.path().join("policy.safetensors");
    let mut old = Ppo::new(OBS, ACT, small(), 9).unwrap();
    old.update(&collect(&old, 4, 40, 0), 0.0).unwrap();
    old.export_policy(&path, &policy_metadata()).unwrap();
    let policy = Policy::load(&path).unwrap();
    // the same network observing two values more
    let wide = OBS + 2;
    let mut ppo = Ppo::new(wide, ACT, small(), 1).unwrap();
    ppo.warm_start(&policy, 1000.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let n = 10;
    let short: Vec<f32> = (0..n * OBS).map(|_| rng.random_range(-5.0..5.0)).collect();
    let long: Vec<f32> = short
        .chunks(OBS)
        .flat_map(|row| {
            let mut r = row.to_vec();
            r.extend([rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)]);
            r
        })
        .collect();
    let (a, b) = (
        policy.act_mean(&short, n).unwrap(),
        ppo.act_mean(&long, n).unwrap(),
    );
    for (x, y) in a.iter().zip(&b) {
        assert!(
            (x - y).abs() < 1e-5,
            "{x} against {y}: the added inputs must start unweighted"
        );
    }
    // the action noise can start lower than the policy's; the mean stays
    assert_eq!(ppo.model().log_std(), policy.log_std());
    ppo.set_log_std(-1.6).unwrap();
    assert!(ppo.model().log_std().iter().all(|&l| l == -1.6f32));
    assert_eq!(bits(&ppo.act_mean(&long, n).unwrap()), bits(&b));
    assert!(ppo.set_log_std(f64::NAN).is_err());
    // fewer inputs than the policy, or another hidden width, is refused
    assert!(Ppo::new(OBS - 1, ACT, small(), 1)
        .unwrap()
        .warm_start(&policy, 1.0)
        .is_err());
    let other = PpoConfig {
        actor_hidden: vec![16, 8],
        ..small()
    };
    assert!(Ppo::new(wide, ACT, other, 1)
        .unwrap()
        .warm_start(&policy, 1.0)
        .is_err());
}

#[test]
fn a_frozen_actor_keeps_its_actions_while_the_critic_learns() {
    let probe: Vec<f32> = (0..3 * OBS)
        .map(|k| (k as f32 * 0.37).sin() * 3.0)
        .collect();
    let mut ppo = Ppo::new(OBS, ACT, small(), 4).unwrap();
    ppo.update(&collect(&ppo, 4, 40, 0), 0.0).unwrap();
    ppo.set_actor_frozen(true);
    let act0 = ppo.act_mean(&probe, 3).unwrap();
    let (actor0, critic0) = (
        ppo.model().actor_params().to_vec(),
        ppo.model().critic_params().to_vec(),
    );
    ppo.update(&collect(&ppo, 4, 40, 1), 0.0).unwrap();
    assert_eq!(bits(&ppo.act_mean(&probe, 3).unwrap()), bits(&act0));
    assert_eq!(ppo.model().actor_params(), &actor0[..]);
    assert_ne!(
        ppo.model().critic_params(),
        &critic0[..],
        "the critic learns"
    );
    ppo.set_actor_frozen(false);
    ppo.update(&collect(&ppo, 4, 40, 2), 0.0).unwrap();
    assert_ne!(bits(&ppo.act_mean(&probe, 3).unwrap()), bits(&act0));
}
