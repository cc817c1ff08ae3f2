//! The two presets of every algorithm: `paper` and `tuned`.
//!
//! `paper` is the chapter's Tables 10.1–10.5 with the gaps filled from the Keras code it was built
//! on (rlcode/reinforcement-learning @2fe6984 for six algorithms, germain-hug/Deep-RL-Keras for
//! D3QN). Its settings are kept; its bugs are not (docs/paper-preset.md lists every deviation):
//!
//! - the 500-step time limit is a truncation (bootstrap), never a failure;
//! - D3QN's dueling mean is per state, not over the whole batch;
//! - A3C's critic regresses each V(s_t) on its own return (the code broadcast a T×T difference),
//!   its entropy bonus is not scaled by the episode length, and a truncated episode bootstraps from
//!   the true final observation;
//! - PER's warm-up transitions are not flagged terminal; new transitions get the table's maximum
//!   priority (the code computed their TD error at insertion);
//! - D3QN sees the 4-d observation, not a stack of 4 frames.
//!
//! Lengths of runs follow the chapter's protocol (500 episodes, no early stop), not the code's
//! budgets and early exits. `tuned` holds fulcrum's settings, chosen by measurement
//! (docs/results.md has the numbers).
//!
//! Both are CartPole's. On the other envs ([`preset_for`]) a preset starts from CartPole's with
//! what cannot carry over changed: no failure reward (Acrobot and MountainCar terminate at their
//! goal), and an episode budget for the env's own episode lengths; on Acrobot the tuned presets
//! of the DQN family, A2C and PPO then change what sweeps there measured better
//! ([`acrobot_tuned`]).

use envs::EnvKind;
use nn::Init;

use crate::config::{
    Algo, Config, Decay, DqnConfig, EpsilonConfig, EvalConfig, ImpalaConfig, LrDecayConfig,
    NetworkConfig, ObsNorm, OptimConfig, PgConfig, PpoConfig, Preset, QLossConfig, SacConfig,
    ScheduleClock, TargetUpdate, Td3Config,
};

/// The configuration of `algo` on CartPole-v1 under `preset` with hidden layers of width
/// `hidden`.
pub fn preset(algo: Algo, preset: Preset, hidden: usize) -> Config {
    match preset {
        Preset::Paper => paper(algo, hidden),
        Preset::Tuned => tuned(algo, hidden),
        Preset::Fast => fast(algo, hidden),
    }
}

/// The configuration of `algo` on `env` under `preset` with hidden layers of width `hidden` (a
/// Gymnasium env that is a shipped one, `gym:CartPole-v1`, gets that one's).
pub fn preset_for(env: EnvKind, algo: Algo, chosen: Preset, hidden: usize) -> Config {
    // Gymnasium's own CartPole-v1 (`gym:CartPole-v1`) is fulcrum's, step for step: its presets.
    if let Some(twin) = env.shipped_twin() {
        let mut config = preset_for(twin, algo, chosen, hidden);
        config.env = env;
        return config;
    }
    // `fast` departs from `tuned` only where it was measured, on CartPole; elsewhere it is the
    // tuned values under its own name.
    let values = match (env, chosen) {
        (EnvKind::CartPole, _) => chosen,
        (_, Preset::Fast) => Preset::Tuned,
        (_, other) => other,
    };
    let mut config = preset(algo, values, hidden);
    config.preset = chosen;
    config.env = env;
    match env {
        EnvKind::CartPole => {}
        EnvKind::Acrobot | EnvKind::MountainCar => {
            config.failure_reward = None;
            // About RL Zoo's budgets (Acrobot DQN 100 k env steps, MountainCar 120 k) at the
            // length of an unsolved episode (500 and 200 steps).
            config.episodes = match env {
                EnvKind::Acrobot => 200,
                _ => 600,
            };
            if values == Preset::Tuned && config.algo.is_value_based() {
                // ε ×0.98 per env step, what every Acrobot and MountainCar table ran with:
                // CartPole's ×0.99 for DQN, DDQN and D3QN was chosen later, on CartPole's seeds.
                config.dqn.epsilon.decay = TUNING_SEEDS_EPSILON;
            }
            if env == EnvKind::Acrobot && values == Preset::Tuned {
                acrobot_tuned(&mut config);
            }
        }
        // A program's own env: CartPole's preset without its failure reward (a termination is
        // the env's own to define), 500 episodes.
        EnvKind::Registered(_) => config.failure_reward = None,
        // No algorithm of this build acts in a box yet (validation says so); the budget is RL
        // Zoo's for SAC and TD3 (Pendulum 20 k env steps: 100 episodes of 200; MountainCarContinuous
        // 50 k: 50 of at most 999).
        EnvKind::Pendulum | EnvKind::MountainCarContinuous => {
            config.failure_reward = None;
            config.episodes = if env == EnvKind::Pendulum { 100 } else { 50 };
            if Algo::GAUSSIAN.contains(&algo) {
                gaussian_pg(&mut config, env);
            }
        }
    }
    config
}

/// A2C and PPO with a Gaussian policy on a box env: RL Zoo's Pendulum-v1 settings where fulcrum
/// has them (its `ppo.yml`, `a2c.yml`), without what it has not — gSDE, running observation and
/// reward normalisation, A2C's RMSprop and its initial log σ of −2 —, Stable-Baselines3's default
/// networks (separate actor and critic of two hidden layers), both envs alike; in place of the
/// running normalisation, observations mapped from the env's bounds to [−1, 1]. PPO's choices by
/// the seed protocol (docs/results.md, *Gaussian PPO on Pendulum-v1*): on seeds 0-9 the bounds'
/// map lifted the median greedy return at hidden 64 from −679 to −196 and Glorot's init on top to
/// −182 (10 of 10 at −200 or better), γ 0.95 to −162; of those two, seeds 100-109 chose γ 0.95.
fn gaussian_pg(c: &mut Config, env: EnvKind) {
    c.network = NetworkConfig {
        trunk_layers: 0,
        head_layers: 2,
        init: Init::GlorotUniform,
        value_init: Init::GlorotUniform,
        obs_norm: ObsNorm::Bounds,
    };
    c.optim.value_lr = None;
    c.optim.max_grad_norm = Some(0.5);
    c.optim.lr_decay = None;
    c.pg.entropy_coef = 0.0;
    match c.algo {
        // n_envs 4 (2 of each of `train`'s 2 actors), n_steps 1024, 10 passes of batches of 64,
        // ε 0.2, λ 0.95, lr 1e-3 (constant), γ 0.95 (RL Zoo's 0.9: chosen above); RL Zoo's
        // budget of 100 k env steps (500 Pendulum episodes).
        Algo::Ppo => {
            c.actors = 1;
            c.envs_per_actor = 2;
            c.pg.rollout_len = 1024;
            c.pg.gae_lambda = 0.95;
            c.pg.value_coef = 0.5;
            c.pg.normalize_advantages = true;
            c.gamma = 0.95;
            c.optim.lr = 1e-3;
            c.ppo = Some(PpoConfig {
                clip: 0.2,
                epochs: 10,
                batch_size: 64,
                value_clip: None,
                target_kl: None,
                anneal_clip: false,
            });
            c.episodes = if env == EnvKind::Pendulum { 500 } else { 100 };
        }
        // n_envs 8 (4 of each of `train`'s 2 actors), n_steps 8, λ 0.9, value weight 0.4, γ 0.9,
        // lr 7e-4 (RL Zoo lowers it linearly to 0 over its 1 M env steps; here it stays); RL
        // Zoo's budget of 1 M env steps (5 000 Pendulum episodes: at 200 k the median greedy
        // return on seeds 0-9 was −415, at 1 M −200). Not swept.
        _ => {
            c.actors = 1;
            c.envs_per_actor = 4;
            c.pg.rollout_len = 8;
            c.pg.gae_lambda = 0.9;
            c.pg.value_coef = 0.4;
            c.pg.normalize_advantages = false;
            c.gamma = 0.9;
            c.optim.lr = 7e-4;
            c.episodes = if env == EnvKind::Pendulum { 5000 } else { 100 };
        }
    }
}

/// What `fulcrum sweep` measured better on Acrobot-v1 than CartPole's tuned settings (docs/tuning.md,
/// seeds 0-9, the greedy return of the final params the criterion, as RL Zoo's
/// benchmark has it). REINFORCE, A3C and IMPALA keep CartPole's settings: not swept there yet.
fn acrobot_tuned(c: &mut Config) {
    match c.algo {
        // Huber loss (δ = 1; Acrobot's returns are −1 a step, so TD errors are large early) and
        // 500 episodes (about half RL Zoo's 100 k env steps): at hidden 32 the final params'
        // greedy median −82.9 (best params −80.0) where CartPole's settings gave −89.6 (−85.1)
        // over 200 episodes; 3-step returns beat 1-step (mean −118 against −157), and a target
        // copied every 250 steps, batches of 128 and a falling rate were no better.
        Algo::Dqn | Algo::Per | Algo::Ddqn | Algo::D3qn => {
            c.dqn.loss = QLossConfig::Huber { delta: 1.0 };
            c.episodes = 500;
        }
        // Rates 7e-4 / 7e-3 (a third of CartPole's) and an entropy bonus of 0.01: at hidden 64
        // solved 10 of 10 in a median 6.7 k env steps, mean −108.6, greedy −85.6 / −84.4
        // (CartPole's: 6 of 10, −184.2, −90.9 / −91.4); 16-step rollouts were worse everywhere.
        Algo::A2c => {
            c.optim.lr = 7e-4;
            c.optim.value_lr = Some(7e-3);
            c.pg.entropy_coef = 0.01;
        }
        // γ 0.99 (CartPole's 0.98 looks 50 steps ahead; a swing-up takes 60-100) and lr 1e-3
        // (CartPole's 5e-3), the rest CartPole's: 10 of 10 solved, mean −120.5, greedy −85.0 /
        // −83.4 (CartPole's settings: 8 of 10, −143.4, −86.7 / −82.3). The best of 32
        // configurations in three sweeps; longer rounds, λ 0.95, slower schedules, more or
        // fewer passes, an entropy bonus and no norm clip were no better. Far from RL Zoo's
        // −73.5, which took 1 M env steps.
        Algo::Ppo => {
            c.gamma = 0.99;
            c.optim.lr = 1e-3;
        }
        _ => {}
    }
}

fn base(algo: Algo, preset: Preset, hidden: usize) -> Config {
    Config {
        env: EnvKind::CartPole,
        algo,
        preset,
        hidden,
        seed: 0,
        episodes: 500,
        actors: 1,
        envs_per_actor: 1,
        gamma: 0.99,
        failure_reward: None,
        eval: EvalConfig {
            every_episodes: 5,
            episodes: 100,
            final_episodes: 100,
        },
        network: NetworkConfig {
            trunk_layers: 2,
            head_layers: 0,
            init: Init::HeUniform,
            value_init: Init::HeUniform,
            obs_norm: ObsNorm::None,
        },
        optim: OptimConfig {
            lr: 1e-3,
            value_lr: None,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: None,
            lr_decay: None,
        },
        dqn: DqnConfig {
            replay_capacity: 2000,
            batch_size: 64,
            min_size: 1000,
            samples_per_insert: 64.0,
            rollout_len: 1,
            n_step: 1,
            double: false,
            dueling: false,
            prioritized: false,
            per_alpha: 0.6,
            per_eps: 0.01,
            per_beta_start: 0.0,
            per_beta_steps: 0,
            loss: QLossConfig::Squared,
            target_update: TargetUpdate::EpisodeEnd,
            epsilon: EpsilonConfig {
                start: 1.0,
                end: 0.01,
                decay: Decay::Exponential { factor: 0.999 },
                clock: ScheduleClock::EnvSteps,
            },
        },
        pg: PgConfig {
            rollout_len: 0,
            entropy_coef: 0.0,
            value_coef: 1.0,
            gae_lambda: 1.0,
            normalize_advantages: false,
            episodes_per_update: 1,
            standardize_returns: false,
            batch_size: 0,
            baseline: false,
        },
        ppo: (algo == Algo::Ppo).then_some(PpoConfig {
            clip: 0.2,
            epochs: 10,
            batch_size: 64,
            value_clip: None,
            target_kl: None,
            anneal_clip: false,
        }),
        impala: (algo == Algo::Impala).then_some(ImpalaConfig {
            rho_bar: 1.0,
            c_bar: 1.0,
            batch_trajectories: 1,
        }),
        sac: (algo == Algo::Sac).then(SacConfig::default),
        td3: (algo == Algo::Td3).then(Td3Config::default),
    }
}

/// The chapter's A2C networks: separate actor and critic, one he_uniform hidden layer each.
const SEPARATE_ONE_LAYER: NetworkConfig = NetworkConfig {
    trunk_layers: 0,
    head_layers: 1,
    init: Init::HeUniform,
    value_init: Init::HeUniform,
    obs_norm: ObsNorm::None,
};

fn paper(algo: Algo, hidden: usize) -> Config {
    let mut c = base(algo, Preset::Paper, hidden);
    match algo {
        // rlcode cartpole_dqn.py / cartpole_ddqn.py: 1 learner step of 64 per env step once the
        // deque holds 1000, ε ×0.999 per env step from the first, target copied at episode end,
        // -100 on failure.
        Algo::Dqn | Algo::Ddqn => {
            c.dqn.double = algo == Algo::Ddqn;
            c.failure_reward = Some(-100.0);
        }
        // rlcode cartpole_only_per.py: train start 2000 steps (the table says 1000), ε decays per
        // learner step, -10 on failure, no IS weights.
        Algo::Per => {
            c.dqn.prioritized = true;
            c.dqn.min_size = 2000;
            c.dqn.epsilon.clock = ScheduleClock::LearnerSteps;
            c.failure_reward = Some(-10.0);
        }
        // germain-hug DDQN --dueling: γ 0.95, lr 2.5e-4, ε 0.8 ×0.99 per learner step with no
        // floor, τ = 1 after every learner step, each env step fits 64 samples as 2 batches of 32
        // once the buffer holds more than 64; memory 2000 as the table says; no shaping.
        Algo::D3qn => {
            c.gamma = 0.95;
            c.optim.lr = 2.5e-4;
            c.network.init = Init::GlorotUniform;
            c.dqn.double = true;
            c.dqn.dueling = true;
            c.dqn.batch_size = 32;
            c.dqn.samples_per_insert = 64.0;
            c.dqn.min_size = 65;
            c.dqn.target_update = TargetUpdate::Soft { tau: 1.0 };
            c.dqn.epsilon = EpsilonConfig {
                start: 0.8,
                end: 0.0,
                decay: Decay::Exponential { factor: 0.99 },
                clock: ScheduleClock::LearnerSteps,
            };
        }
        // rlcode cartpole_reinforce.py: one update per episode, returns standardised per
        // episode, Keras fit with shuffled batches of 32, glorot init, -100 on failure.
        Algo::Reinforce => {
            c.network.init = Init::GlorotUniform;
            c.pg.standardize_returns = true;
            c.pg.batch_size = 32;
            c.failure_reward = Some(-100.0);
        }
        // rlcode cartpole_a3c.py: 8 workers, a shared 24 layer then a 24 layer per head,
        // update at episode end with Monte-Carlo returns, entropy 0.01, raw rewards.
        Algo::A3c => {
            c.actors = 8;
            c.network = NetworkConfig {
                trunk_layers: 1,
                head_layers: 1,
                init: Init::GlorotUniform,
                value_init: Init::HeUniform,
                obs_norm: ObsNorm::None,
            };
            c.pg.rollout_len = 0;
            c.pg.entropy_coef = 0.01;
        }
        // rlcode cartpole_a2c.py: separate actor and critic with one hidden layer each, one
        // update per env step (TD(0) advantage), actor lr 1e-3, critic lr 5e-3, -100 on failure.
        Algo::A2c => {
            c.network = SEPARATE_ONE_LAYER;
            c.optim.value_lr = Some(5e-3);
            c.pg.rollout_len = 1;
            c.failure_reward = Some(-100.0);
        }
        // Not in the chapter: its A2C's separate one-layer networks under the PPO paper's
        // settings as Stable-Baselines3's defaults keep them (10 passes of batches of 64, lr
        // 3e-4, ε 0.2, GAE λ 0.95, value weight 0.5, advantages normalised per batch), with
        // rounds of 256 steps per actor instead of 2 048 (so that 500 CartPole episodes hold more
        // than a handful of rounds) and without SB3's gradient clipping.
        Algo::Ppo => {
            c.network = SEPARATE_ONE_LAYER;
            c.optim.lr = 3e-4;
            c.pg.rollout_len = 256;
            c.pg.gae_lambda = 0.95;
            c.pg.value_coef = 0.5;
            c.pg.normalize_advantages = true;
        }
        // Not in the chapter: its A3C (8 actors, a shared 24 layer then a 24 layer per head,
        // entropy 0.01, raw rewards) under the IMPALA paper's V-trace settings (ρ̄ = c̄ = 1, λ =
        // 1, value weight 0.5, trajectories of 20 steps), a learner step on 8 trajectories (the
        // actors' number, where the paper batched 32 of its hundreds of actors).
        Algo::Impala => {
            c.actors = 8;
            c.network = NetworkConfig {
                trunk_layers: 1,
                head_layers: 1,
                init: Init::GlorotUniform,
                value_init: Init::HeUniform,
                obs_norm: ObsNorm::None,
            };
            c.pg.rollout_len = 20;
            c.pg.entropy_coef = 0.01;
            c.pg.value_coef = 0.5;
            c.impala = Some(ImpalaConfig {
                rho_bar: 1.0,
                c_bar: 1.0,
                batch_trajectories: 8,
            });
        }
        // Not in the chapter, and they have no paper preset (validation says so):
        // Stable-Baselines3's defaults, as `base` has them.
        Algo::Sac | Algo::Td3 => {}
    }
    c
}

/// SAC as RL Zoo runs it on Pendulum-v1 (its `sac.yml`: learning rate 1e-3, the rest
/// Stable-Baselines3's defaults — τ 0.005, α learned from 1 toward −dim(A), batches of 256, 100
/// random steps, one update per env step, γ 0.99), one actor of one env; evaluated every 10
/// episodes on 20 (an evaluation of 100 Pendulum episodes is 20 000 env steps, RL Zoo's whole
/// budget), on 100 at the end.
fn sac_tuned(c: &mut Config) {
    c.actors = 1;
    c.envs_per_actor = 1;
    c.optim.lr = 1e-3;
    c.eval.every_episodes = 10;
    c.eval.episodes = 20;
    c.sac = Some(SacConfig::default());
}

/// TD3 as RL Zoo runs it on Pendulum-v1 (its `td3.yml`: γ 0.98, 200 000 transitions, 10 000
/// random steps, Gaussian exploration noise of 0.1, learning rate 1e-3, one update per env step;
/// the rest Stable-Baselines3's defaults), one actor of one env, evaluated as SAC is.
fn td3_tuned(c: &mut Config) {
    c.actors = 1;
    c.envs_per_actor = 1;
    c.gamma = 0.98;
    c.optim.lr = 1e-3;
    c.eval.every_episodes = 10;
    c.eval.episodes = 20;
    c.td3 = Some(Td3Config {
        replay_capacity: 200_000,
        learning_starts: 10_000,
        ..Td3Config::default()
    });
}

/// The DQN family's ε decay per env step that *Tuning* chose on seeds 0-9 (×0.98): what `fast`
/// and every table off CartPole ran with, and PER's tuned preset (its choosing seeds kept it).
const TUNING_SEEDS_EPSILON: Decay = Decay::Exponential { factor: 0.98 };

/// The tuned preset with the DQN family at one learner step of a batch per env step, not four,
/// and ε ×0.98 per env step: the learner is the DQN family's bottleneck, so this solves in
/// several times less wall time, in about as many env steps, at a lower mean reward over 500
/// episodes (docs/results.md: time to solve beside SB3's PPO, and the fast preset's chapter
/// table). The ε factor is the one its time-to-solve measurements ran with; the ×0.99 that the
/// tuned DQN, DDQN and D3QN took for the chapter's metrics solved fewer seeds at one step per env
/// step (DQN on the local backend 8 of 10, against 10).
fn fast(algo: Algo, hidden: usize) -> Config {
    let mut c = tuned(algo, hidden);
    c.preset = Preset::Fast;
    if algo.is_value_based() {
        c.dqn.samples_per_insert = c.dqn.batch_size as f64;
        c.dqn.epsilon.decay = TUNING_SEEDS_EPSILON;
    }
    c
}

fn tuned(algo: Algo, hidden: usize) -> Config {
    let mut c = base(algo, Preset::Tuned, hidden);
    if algo == Algo::Sac {
        sac_tuned(&mut c);
        return c;
    }
    if algo == Algo::Td3 {
        td3_tuned(&mut c);
        return c;
    }
    c.actors = 2;
    if algo.is_value_based() {
        // One actor: with two interleaved actors every variant measured worse (DDQN h32, 4 seeds:
        // mean 278 and rise 320 against 309 and 42); why is an open question.
        c.actors = 1;
        // Measured (docs/tuning.md, 10 seeds each, DDQN h32): 3-step returns made the curves
        // stay at 500 once there (the one-step variants kept dipping to 200-300); four learner
        // steps per env step, learning rate 1e-3, a fast ε decay (×0.98 per env step: 0.01 after
        // 230 steps; 0.99: mean 450, rise 91; 0.97: 426 / 204) and an early start learn in fewer
        // episodes;
        // a table that never overwrites (250 000 > every run's env steps) keeps the early
        // failures. The −100 failure reward stays (it speeds learning
        // markedly; Huber loss with it does not learn at all).
        c.optim.lr = 1e-3;
        c.failure_reward = Some(-100.0);
        c.dqn.replay_capacity = 250_000;
        c.dqn.min_size = 200;
        c.dqn.samples_per_insert = 256.0;
        c.dqn.n_step = 3;
        // ε ×0.98 ranked first on the tuning seeds 0-9 (DDQN: mean 458 against 450 at ×0.99);
        // on the choosing seeds 100-109 ×0.99 ranked first for DQN, DDQN and D3QN (447 / 460 /
        // 448 against 433 / 452 / 436) and ×0.98 for PER (455 against 423), so by the protocol
        // each has the one its second seed set chose.
        c.dqn.epsilon.decay = if algo == Algo::Per {
            TUNING_SEEDS_EPSILON
        } else {
            Decay::Exponential { factor: 0.99 }
        };
        c.dqn.double = matches!(algo, Algo::Ddqn | Algo::D3qn);
        c.dqn.dueling = algo == Algo::D3qn;
        if algo == Algo::Per {
            c.dqn.prioritized = true;
            c.dqn.per_alpha = 0.6;
            c.dqn.per_eps = 0.01;
            c.dqn.per_beta_start = 0.4;
            c.dqn.per_beta_steps = 50_000;
        }
        return c;
    }
    match algo {
        // Measured (docs/tuning.md, 10 seeds at h64): one actor (an update per episode), a
        // learned baseline, a constant learning rate of 7e-3. On the tuning seeds 0-9 the rate
        // falling to a tenth over 250 updates ranked first (mean 299 against 267); on the
        // choosing seeds 100-109 the constant rate did (299, 10 of 10 solved, against 257 and 5),
        // so by the protocol it is the preset (2e-3 with two actors: 183 / 380 on 0-9).
        Algo::Reinforce => {
            c.actors = 1;
            c.optim.lr = 7e-3;
            c.failure_reward = Some(-100.0);
            c.pg.baseline = true;
            c.pg.value_coef = 0.5;
            c.pg.standardize_returns = true;
        }
        // Measured (10 seeds at h64): one actor, 4-step rollouts, actor 2e-3 and critic 2e-2
        // falling to a twentieth over 15 000 updates (mean 393, rise 156, settled at 205; the
        // chapter's one-step updates at constant rates: 218 / 141 / never). With two actors at
        // one barrier the updates per episode halve and every variant measured worse. (Global
        // gradient-norm clipping broke every actor-critic variant we tried: the critic's large
        // early gradients scale the actor's to nothing.)
        Algo::A2c => {
            c.actors = 1;
            c.network = SEPARATE_ONE_LAYER;
            c.optim.lr = 2e-3;
            c.optim.value_lr = Some(2e-2);
            c.optim.lr_decay = Some(LrDecayConfig {
                final_fraction: 0.05,
                learner_steps: 15_000,
            });
            c.pg.rollout_len = 4;
            c.pg.value_coef = 0.5;
            c.failure_reward = Some(-100.0);
        }
        // Measured (10 seeds at h64): four actors, 16-step rollouts, actor 3e-3 and critic 1e-2
        // falling to a tenth over 8 000 gradients (mean 341, rise 216, settled at 393; 8-step
        // rollouts at 1e-3 / 5e-3 with two actors: 225 / 371 / 437).
        Algo::A3c => {
            c.actors = 4;
            c.network = SEPARATE_ONE_LAYER;
            c.optim.lr = 3e-3;
            c.optim.value_lr = Some(1e-2);
            c.optim.lr_decay = Some(LrDecayConfig {
                final_fraction: 0.1,
                learner_steps: 8_000,
            });
            c.pg.rollout_len = 16;
            c.pg.value_coef = 0.5;
            c.pg.entropy_coef = 0.001;
            c.failure_reward = Some(-100.0);
        }
        // From RL Zoo's CartPole-v1 settings (γ 0.98, GAE λ 0.8, 20 passes, no entropy bonus,
        // lr and ε falling linearly, two hidden layers per network as its MlpPolicy has), then
        // measured (docs/tuning.md, 31 configurations on seeds 0-9, the best three checked on
        // seeds 100-109): rounds of 8 envs × 8 steps (two actors of four envs) in batches of
        // 64, lr 5e-3, gradients clipped to norm 0.5 — solved 10 of 10 on both seed sets in a
        // median 0.36 s, 15.6 k and 18.7 k env steps, 93 and 114 episodes (RL Zoo's own rounds
        // of 8 × 32 steps in one batch of 256 at lr 1e-3: 8 of 10, 1.04 s, 46 k, 417). The
        // rates fall to a hundredth over 7 800 learner steps (390 rounds, 25 k env steps).
        Algo::Ppo => {
            c.actors = 2;
            c.envs_per_actor = 4;
            c.gamma = 0.98;
            c.network = NetworkConfig {
                trunk_layers: 0,
                head_layers: 2,
                init: Init::HeUniform,
                value_init: Init::HeUniform,
                obs_norm: ObsNorm::None,
            };
            c.optim.lr = 5e-3;
            c.optim.max_grad_norm = Some(0.5);
            c.optim.lr_decay = Some(LrDecayConfig {
                final_fraction: 0.01,
                learner_steps: 7_800,
            });
            c.pg.rollout_len = 8;
            c.pg.gae_lambda = 0.8;
            c.pg.value_coef = 0.5;
            c.pg.normalize_advantages = true;
            c.ppo = Some(PpoConfig {
                clip: 0.2,
                epochs: 20,
                batch_size: 64,
                value_clip: None,
                target_kl: None,
                anneal_clip: true,
            });
        }
        // From A3C's tuned settings (four actors of separate one-layer networks, 16-step
        // trajectories, rates falling to a tenth over 8 000 learner steps), then measured
        // (docs/tuning.md, 32 configurations on seeds 0-9, the best three checked on seeds
        // 100-109): one trajectory per learner step, actor 7e-3 and critic 3e-2, entropy 0.01 —
        // solved 10 of 10 on both seed sets in a median 0.22 s and 0.43 s, 140 and 177 episodes
        // (A3C's rates: 0.86 s, 331 episodes; two or four trajectories a step solved fewer).
        Algo::Impala => {
            c.actors = 4;
            c.network = SEPARATE_ONE_LAYER;
            c.optim.lr = 7e-3;
            c.optim.value_lr = Some(3e-2);
            c.optim.lr_decay = Some(LrDecayConfig {
                final_fraction: 0.1,
                learner_steps: 8_000,
            });
            c.pg.rollout_len = 16;
            c.pg.value_coef = 0.5;
            c.pg.entropy_coef = 0.01;
            c.failure_reward = Some(-100.0);
            c.impala = Some(ImpalaConfig {
                rho_bar: 1.0,
                c_bar: 1.0,
                batch_trajectories: 1,
            });
        }
        _ => unreachable!("value-based algorithms returned above"),
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-component env that declares no observation bounds.
    #[derive(Debug, Clone, Copy)]
    struct Unbounded;

    impl envs::Dynamics for Unbounded {
        const ID: &'static str = "Unbounded-v0";
        const ACTIONS: envs::ActionSpace = envs::ActionSpace::Discrete(2);
        const OBS_DIM: usize = 1;
        const MAX_EPISODE_STEPS: u32 = 10;
        const REWARD_THRESHOLD: Option<f64> = Some(5.0);
        const REWARD_BOUNDS: envs::RewardBounds = envs::RewardBounds::constant(1.0, 1.0);
        type Action = u8;
        type State = [f64; 1];
        type Obs = [f32; 1];

        fn state_from(values: &[f64]) -> Option<[f64; 1]> {
            values.try_into().ok()
        }
        fn reset_state(_: &mut envs::seeding::Pcg64) -> [f64; 1] {
            [0.0]
        }
        fn step(s: &[f64; 1], action: u8) -> [f64; 1] {
            [s[0] + f64::from(action)]
        }
        fn terminated(_: &[f64; 1]) -> bool {
            false
        }
        fn reward(_: &[f64; 1], _: u8, _: bool) -> f64 {
            1.0
        }
        fn observe(s: &[f64; 1]) -> [f32; 1] {
            [s[0] as f32]
        }
    }

    #[test]
    fn an_observation_map_of_bounds_needs_an_env_that_bounds_a_component() {
        let kind = envs::register::<Unbounded>("test-unbounded").expect("registered");
        let mut config = preset_for(kind, Algo::A2c, Preset::Tuned, 8);
        config.validate().expect("valid without a map");
        config.network.obs_norm = ObsNorm::Bounds;
        let err = config.validate().expect_err("no bounds to map").to_string();
        assert!(
            err.contains("network.obs_norm") && err.contains("Unbounded-v0 bounds none"),
            "{err}"
        );
        let mut mountain_car = preset_for(EnvKind::MountainCar, Algo::A2c, Preset::Tuned, 8);
        mountain_car.network.obs_norm = ObsNorm::Bounds;
        mountain_car
            .validate()
            .expect("MountainCar bounds both components");
        assert!(mountain_car.net_spec().input_norm.is_some());
    }

    #[test]
    fn every_preset_validates_at_every_hidden_size() {
        for algo in Algo::ALL {
            for p in [Preset::Paper, Preset::Tuned, Preset::Fast] {
                for hidden in [24, 32, 64] {
                    let c = preset(algo, p, hidden);
                    c.validate()
                        .unwrap_or_else(|e| panic!("{algo:?} {p:?} {hidden}: {e}"));
                    nn::Network::new(c.net_spec()).expect("valid network");
                }
            }
        }
    }

    #[test]
    fn every_env_preset_validates_and_only_acrobot_tuned_and_the_gaussian_ones_depart_from_the_shared_changes()
     {
        for env in EnvKind::ALL {
            for algo in Algo::every() {
                for p in [Preset::Paper, Preset::Tuned, Preset::Fast] {
                    let c = preset_for(env, algo, p, 32);
                    if !algo.acts_in(&env.action_space()) {
                        // Refused by name: an algorithm in another kind of action space.
                        let e = c.validate().expect_err("an algorithm in another space");
                        assert_eq!(e.field, "env");
                        continue;
                    }
                    if Algo::CONTINUOUS.contains(&algo) && p == Preset::Paper {
                        let e = c.validate().expect_err("the chapter has no SAC or TD3");
                        assert_eq!(e.field, "preset");
                        continue;
                    }
                    c.validate()
                        .unwrap_or_else(|e| panic!("{env} {algo:?} {p:?}: {e}"));
                    // What every env other than CartPole changes, and nothing else, except
                    // Acrobot's tuned settings.
                    // Off CartPole, fast is tuned under its own name.
                    let values = if env != EnvKind::CartPole && p == Preset::Fast {
                        Preset::Tuned
                    } else {
                        p
                    };
                    let mut shared = preset(algo, values, 32);
                    (shared.env, shared.preset) = (env, p);
                    if env != EnvKind::CartPole {
                        shared.failure_reward = None;
                        shared.episodes = c.episodes;
                        if values == Preset::Tuned && algo.is_value_based() {
                            shared.dqn.epsilon.decay = TUNING_SEEDS_EPSILON;
                        }
                    }
                    let acrobot_tuned = env == EnvKind::Acrobot && p != Preset::Paper;
                    let swept = algo.is_value_based() || matches!(algo, Algo::A2c | Algo::Ppo);
                    // A2C's and PPO's Gaussian settings on a box env, every preset.
                    let gaussian = matches!(env.action_space(), envs::ActionSpace::Box(_))
                        && Algo::GAUSSIAN.contains(&algo);
                    assert_eq!(
                        c == shared,
                        !(gaussian || (acrobot_tuned && swept)),
                        "{env} {algo:?} {p:?}"
                    );
                }
            }
        }
        let ddqn = preset_for(EnvKind::Acrobot, Algo::Ddqn, Preset::Tuned, 32);
        assert_eq!(ddqn.dqn.loss, QLossConfig::Huber { delta: 1.0 });
        assert_eq!(ddqn.episodes, 500);
    }

    #[test]
    fn the_tuned_dqn_family_has_the_epsilon_decay_its_choosing_seeds_chose_on_cartpole_only() {
        for algo in Algo::ALL.into_iter().filter(|a| a.is_value_based()) {
            let chosen = if algo == Algo::Per { 0.98 } else { 0.99 };
            for (p, factor) in [(Preset::Tuned, chosen), (Preset::Fast, 0.98)] {
                assert_eq!(
                    preset(algo, p, 32).dqn.epsilon.decay,
                    Decay::Exponential { factor },
                    "{algo:?} {p:?}"
                );
                for env in [EnvKind::Acrobot, EnvKind::MountainCar] {
                    assert_eq!(
                        preset_for(env, algo, p, 32).dqn.epsilon.decay,
                        Decay::Exponential { factor: 0.98 },
                        "{env} {algo:?} {p:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn fast_is_tuned_with_one_learner_step_per_env_step_and_epsilon_0_98_for_the_dqn_family_on_cartpole()
     {
        for algo in Algo::ALL {
            let (tuned, fast) = (
                preset(algo, Preset::Tuned, 32),
                preset(algo, Preset::Fast, 32),
            );
            assert_eq!(fast.preset, Preset::Fast);
            let mut back = fast.clone();
            back.preset = Preset::Tuned;
            if algo.is_value_based() {
                assert_eq!(fast.dqn.samples_per_insert, fast.dqn.batch_size as f64);
                assert_eq!(
                    tuned.dqn.samples_per_insert,
                    4.0 * tuned.dqn.batch_size as f64
                );
                back.dqn.samples_per_insert = tuned.dqn.samples_per_insert;
                back.dqn.epsilon.decay = tuned.dqn.epsilon.decay;
            }
            assert_eq!(back, tuned, "{algo:?}");
            // Off CartPole, the tuned values under fast's name.
            let mut acrobot = preset_for(EnvKind::Acrobot, algo, Preset::Fast, 32);
            assert_eq!(acrobot.preset, Preset::Fast);
            acrobot.preset = Preset::Tuned;
            assert_eq!(
                acrobot,
                preset_for(EnvKind::Acrobot, algo, Preset::Tuned, 32)
            );
        }
    }

    #[test]
    fn paper_presets_follow_the_chapter_tables() {
        let dqn = preset(Algo::Dqn, Preset::Paper, 24);
        assert_eq!(
            (dqn.gamma, dqn.optim.lr, dqn.dqn.batch_size),
            (0.99, 1e-3, 64)
        );
        assert_eq!((dqn.dqn.replay_capacity, dqn.dqn.min_size), (2000, 1000));
        let d3qn = preset(Algo::D3qn, Preset::Paper, 24);
        assert_eq!((d3qn.gamma, d3qn.optim.lr), (0.95, 2.5e-4));
        assert_eq!(d3qn.dqn.target_update, TargetUpdate::Soft { tau: 1.0 });
        let a2c = preset(Algo::A2c, Preset::Paper, 24);
        assert_eq!((a2c.optim.lr, a2c.optim.value_lr), (1e-3, Some(5e-3)));
        assert_eq!(a2c.network.trunk_layers, 0);
        let a3c = preset(Algo::A3c, Preset::Paper, 24);
        assert_eq!((a3c.actors, a3c.pg.entropy_coef), (8, 0.01));
    }

    #[test]
    fn config_hash_changes_with_any_field() {
        let a = preset(Algo::Ddqn, Preset::Tuned, 32);
        let mut b = a.clone();
        assert_eq!(a.config_hash(), b.config_hash());
        b.dqn.batch_size += 1;
        assert_ne!(a.config_hash(), b.config_hash());
    }
}
