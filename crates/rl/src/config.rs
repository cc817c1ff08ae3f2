//! The resolved configuration of a run and its hash; its validation is in `config/validate.rs`.
//!
//! A [`Config`] is complete: a preset ([`crate::presets`]) fills every field, a config file and
//! flags override fields one by one, and [`crate::ValidConfig::new`] checks every value once and
//! lays out the network. Code past validation takes the `ValidConfig` and never re-checks. Every
//! field has a doc comment; it is what `config.toml` in a run directory means.

use envs::EnvKind;
use nn::{AdamConfig, HeadKind, HeadSpec, Init, InputNorm, NetSpec};
use serde::{Deserialize, Serialize};

mod validate;

pub use validate::{ConfigError, MAX_REPLAY_CAPACITY};

/// The algorithms: the chapter's seven, then PPO and IMPALA, then SAC and TD3 for continuous
/// actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Deep Q-network.
    Dqn,
    /// DQN with proportional prioritized replay.
    Per,
    /// Double DQN.
    Ddqn,
    /// Dueling double DQN.
    D3qn,
    /// Monte-Carlo policy gradient.
    Reinforce,
    /// Synchronous advantage actor-critic: a barrier per update; a softmax policy, or on a
    /// box env a diagonal Gaussian one.
    A2c,
    /// Asynchronous advantage actor-critic: actors send gradients.
    A3c,
    /// Proximal policy optimisation: A2C's barrier, then several epochs of clipped updates on
    /// each round's rollouts; a softmax policy, or on a box env a diagonal Gaussian one (the
    /// default algorithm there).
    Ppo,
    /// Importance-weighted actor-learner: actors stream trajectories with their behaviour
    /// policy's log-probabilities; the learner batches them as they come and corrects for the
    /// policy lag with V-trace.
    Impala,
    /// Soft actor-critic: twin critics with Polyak targets, a tanh-squashed Gaussian policy and
    /// a learned temperature, for continuous actions; through the replay server.
    Sac,
    /// Twin delayed DDPG: twin critics, a deterministic policy updated every few critic steps,
    /// noise on the target's actions; for continuous actions; through the replay server.
    Td3,
}

impl Algo {
    /// The algorithms for continuous actions only.
    pub const CONTINUOUS: [Algo; 2] = [Algo::Sac, Algo::Td3];

    /// The policy-gradient algorithms that act in a box too, with a diagonal Gaussian policy
    /// (state-independent log σ; the sample clipped to the box when stepping).
    pub const GAUSSIAN: [Algo; 2] = [Algo::A2c, Algo::Ppo];

    /// Every algorithm that acts in a discrete space: the chapter's, in its order, then PPO and
    /// IMPALA (what `--algos all` runs; [`Algo::CONTINUOUS`] are the others).
    pub const ALL: [Algo; 9] = [
        Algo::Dqn,
        Algo::Per,
        Algo::Ddqn,
        Algo::D3qn,
        Algo::Reinforce,
        Algo::A3c,
        Algo::A2c,
        Algo::Ppo,
        Algo::Impala,
    ];

    /// Every algorithm: [`Algo::ALL`], then [`Algo::CONTINUOUS`].
    pub fn every() -> impl Iterator<Item = Algo> {
        Algo::ALL.into_iter().chain(Algo::CONTINUOUS)
    }

    /// The lower-case name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Dqn => "dqn",
            Algo::Per => "per",
            Algo::Ddqn => "ddqn",
            Algo::D3qn => "d3qn",
            Algo::Reinforce => "reinforce",
            Algo::A2c => "a2c",
            Algo::A3c => "a3c",
            Algo::Ppo => "ppo",
            Algo::Impala => "impala",
            Algo::Sac => "sac",
            Algo::Td3 => "td3",
        }
    }

    /// The chapter's name for it (PPO and IMPALA are not in the chapter).
    pub fn paper_name(self) -> &'static str {
        match self {
            Algo::Dqn => "DQN",
            Algo::Per => "DQN + Per",
            Algo::Ddqn => "DDQN",
            Algo::D3qn => "D3QN",
            Algo::Reinforce => "Reinforce",
            Algo::A2c => "A2C",
            Algo::A3c => "A3C",
            Algo::Ppo => "PPO",
            Algo::Impala => "IMPALA",
            Algo::Sac => "SAC",
            Algo::Td3 => "TD3",
        }
    }

    /// A value-based algorithm (the DQN family: Q values of discrete actions, through a replay
    /// table).
    pub fn is_value_based(self) -> bool {
        matches!(self, Algo::Dqn | Algo::Per | Algo::Ddqn | Algo::D3qn)
    }

    /// A distributed run of it follows from its seed alone: a synchronous family (the barrier),
    /// or `lockstep` (the local backend always does). An asynchronous one's episodes depend on
    /// which params each actor held when, which the machine's timing decides.
    pub fn reproducible_from_seed(self, lockstep: bool) -> bool {
        lockstep || self.family() == Family::Barrier
    }

    /// How the algorithm's data flows between actors and the learner (ARCHITECTURE §3).
    pub fn family(self) -> Family {
        match self {
            Algo::Dqn | Algo::Per | Algo::Ddqn | Algo::D3qn | Algo::Sac | Algo::Td3 => {
                Family::Replay
            }
            Algo::A3c => Family::Gradients,
            Algo::A2c | Algo::Reinforce | Algo::Ppo => Family::Barrier,
            Algo::Impala => Family::Trajectories,
        }
    }

    /// The algorithm acts in `space`: SAC and TD3 only in a box; the DQN family (through Q
    /// values), REINFORCE, A3C and IMPALA (through a softmax) only in a discrete space; A2C and
    /// PPO in either (a softmax, or [`Algo::GAUSSIAN`]'s Gaussian).
    pub fn acts_in(self, space: &envs::ActionSpace) -> bool {
        match space {
            envs::ActionSpace::Discrete(_) => !Algo::CONTINUOUS.contains(&self),
            envs::ActionSpace::Box(_) => {
                Algo::CONTINUOUS.contains(&self) || Algo::GAUSSIAN.contains(&self)
            }
        }
    }

    /// Parses a name as written by [`Algo::name`].
    pub fn parse(name: &str) -> Option<Algo> {
        Algo::every().find(|a| a.name() == name)
    }
}

/// The four data flows of ARCHITECTURE §3: what an actor sends, and how the learner takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// The DQN family: actors send rollouts to the replay server, the learner samples batches
    /// from it under the rate limiter.
    Replay,
    /// A3C: actors send the gradients of their own rollouts; the learner applies each as it
    /// arrives.
    Gradients,
    /// A2C, REINFORCE and PPO: one message per actor at each params version; one update (PPO:
    /// one round of epochs) on their union, in actor order.
    Barrier,
    /// IMPALA: actors send trajectories to the learner, which batches them from any actors as
    /// they arrive; actors never wait for an update.
    Trajectories,
}

/// Which preset a config started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The chapter's settings (gaps filled from the code it was built on, its bugs fixed).
    Paper,
    /// fulcrum's measured best settings for the chapter's metrics over its 500 episodes (mean
    /// reward, rise and settling time).
    Tuned,
    /// fulcrum's measured best settings for wall time to a solved run and a verified agent: the
    /// tuned ones, except that the DQN family on CartPole-v1 does one learner step per env step
    /// instead of four, with ε ×0.98 per env step (fewer updates: less time to solve, a lower
    /// mean over 500 episodes;
    /// docs/results.md). What `fulcrum train` runs unless told otherwise.
    Fast,
}

impl Preset {
    /// The lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Tuned => "tuned",
            Preset::Fast => "fast",
        }
    }
}

/// This file's text: the config keys' meanings are its doc comments
/// (`rundir::config_reference` reads them, so the reference cannot drift from the definitions).
pub const SOURCE: &str = include_str!("config.rs");

/// A resolved run configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The environment.
    pub env: EnvKind,
    /// The algorithm.
    pub algo: Algo,
    /// The preset the other values started from.
    pub preset: Preset,
    /// Width of every hidden layer.
    pub hidden: usize,
    /// The one seed every RNG stream of the run derives from.
    pub seed: u64,
    /// Episode budget of the run (all actors together).
    pub episodes: u64,
    /// Number of actors.
    pub actors: usize,
    /// Envs each actor steps at once (with batched inference).
    pub envs_per_actor: usize,
    /// Discount factor γ.
    pub gamma: f32,
    /// Reward that replaces CartPole's +1 on a terminating step (the chapter's code used -100);
    /// absent: +1. The logged return is always the environment's own. Not for Acrobot and
    /// MountainCar, which terminate by reaching their goal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure_reward: Option<f32>,
    /// Greedy evaluation during training and at the end.
    pub eval: EvalConfig,
    /// Network shape.
    pub network: NetworkConfig,
    /// Optimiser.
    pub optim: OptimConfig,
    /// Settings of the value-based algorithms (DQN, PER, DDQN, D3QN).
    pub dqn: DqnConfig,
    /// Settings of the policy-gradient algorithms (REINFORCE, A2C, A3C, PPO).
    pub pg: PgConfig,
    /// PPO's own settings (only in a PPO run's config).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ppo: Option<PpoConfig>,
    /// IMPALA's own settings (only in an IMPALA run's config).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impala: Option<ImpalaConfig>,
    /// SAC's own settings (only in a SAC run's config).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sac: Option<SacConfig>,
    /// TD3's own settings (only in a TD3 run's config).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub td3: Option<Td3Config>,
}

/// Greedy evaluation (`rl::eval`): during training on the validation episodes, at the end on
/// the final ones.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Evaluate the learner's params every this many episodes of training (0: never).
    pub every_episodes: u64,
    /// Episodes of each evaluation during training (the same validation episodes every time).
    pub episodes: u32,
    /// Episodes of the evaluation at the end of the run (of the final params, and of the best).
    pub final_episodes: u32,
}

/// Network shape: `trunk_layers` shared hidden layers, then `head_layers` per head, all of width
/// `hidden`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// Shared hidden ReLU layers.
    pub trunk_layers: usize,
    /// Hidden ReLU layers of each head (actor-critic: separate networks when `trunk_layers` is 0).
    pub head_layers: usize,
    /// Initialiser of the trunk and of the Q or policy head.
    pub init: Init,
    /// Initialiser of the value head (actor-critic).
    pub value_init: Init,
    /// What the network does to an observation before its first layer. Left out of a config's
    /// text when `none`, so the configs (and hashes) of runs before it are unchanged.
    #[serde(default, skip_serializing_if = "ObsNorm::is_none")]
    pub obs_norm: ObsNorm,
}

/// How a network's input is normalised (`network.obs_norm`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsNorm {
    /// The observation as the env gives it.
    #[default]
    None,
    /// Each component the env bounds (its Gymnasium observation space: MountainCar's position
    /// and velocity, Acrobot's cosines, sines and velocities, CartPole's position and angle)
    /// mapped onto [−1, 1] by a fixed affine map; unbounded components as they are. Fixed, so
    /// every actor and learner applies the same map with nothing to synchronise, and an export
    /// folds it into the layers that read the input.
    Bounds,
}

impl ObsNorm {
    /// `none`.
    pub fn is_none(&self) -> bool {
        *self == ObsNorm::None
    }
}

/// Adam's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    /// Learning rate (of the whole network, or of the policy part when `value_lr` is set).
    pub lr: f32,
    /// Learning rate of the value head's own layers, if it differs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_lr: Option<f32>,
    /// Adam β1.
    pub beta1: f32,
    /// Adam β2.
    pub beta2: f32,
    /// Adam ε.
    pub eps: f32,
    /// Clip gradients to this global norm, if set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_grad_norm: Option<f32>,
    /// Anneal every learning rate linearly over Adam steps, if set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_decay: Option<LrDecayConfig>,
}

/// Linear learning-rate decay: each rate falls to `final_fraction` of itself over `learner_steps`
/// Adam steps (learner steps; REINFORCE: its mini-batches), then stays there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LrDecayConfig {
    /// Fraction of each rate left at the end, in (0, 1].
    pub final_fraction: f32,
    /// Adam steps the decay lasts.
    pub learner_steps: u64,
}

/// How the target network follows the online network.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum TargetUpdate {
    /// Hard copy whenever an episode ends (the chapter's code).
    EpisodeEnd,
    /// Hard copy every `learner_steps` learner steps.
    Period {
        /// Learner steps between copies.
        learner_steps: u64,
    },
    /// `target ← τ online + (1 - τ) target` after every learner step.
    Soft {
        /// τ in (0, 1].
        tau: f32,
    },
}

/// Which clock an ε schedule follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleClock {
    /// Env steps of the run (each actor counts its own steps times the number of actors).
    EnvSteps,
    /// Learner steps (the params version the actor acts with).
    LearnerSteps,
}

/// How ε goes from `start` to `end`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum Decay {
    /// `ε_t = max(end, start · factorᵗ)`.
    Exponential {
        /// Multiplier per tick, in (0, 1].
        factor: f64,
    },
    /// Straight line from `start` to `end` over `ticks`, then `end`.
    Linear {
        /// Ticks to reach `end`.
        ticks: u64,
    },
}

/// An ε-greedy exploration schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpsilonConfig {
    /// ε at tick 0.
    pub start: f64,
    /// Floor of ε.
    pub end: f64,
    /// Shape of the decay.
    pub decay: Decay,
    /// What a tick is.
    pub clock: ScheduleClock,
}

/// The per-sample loss of the Q regression.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum QLossConfig {
    /// `δ²` (Keras' and PyTorch's MSE on the taken action).
    Squared,
    /// Huber with threshold `delta`.
    Huber {
        /// κ > 0.
        delta: f32,
    },
}

/// Settings of the DQN family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnConfig {
    /// Transitions the replay table holds (oldest overwritten first).
    pub replay_capacity: usize,
    /// Transitions per learner step.
    pub batch_size: usize,
    /// Rate limiter: no learner step before the table holds this many transitions.
    pub min_size: usize,
    /// Rate limiter: transitions sampled per transition inserted (`batch_size` = one learner step
    /// per env step).
    pub samples_per_insert: f64,
    /// Env steps per rollout an actor sends (per env).
    pub rollout_len: usize,
    /// Steps of the return each transition carries (1: one-step Q-learning; n: the n-step target
    /// `Σ_{k<n} γ^k r_{t+k} + γ^n max_a Q(s_{t+n}, a)`).
    pub n_step: usize,
    /// Double DQN target: argmax from the online network, value from the target network.
    pub double: bool,
    /// Dueling head `V + A - mean(A)`.
    pub dueling: bool,
    /// Proportional prioritized replay.
    pub prioritized: bool,
    /// PER exponent α of `p = (|δ| + ε)^α`.
    pub per_alpha: f64,
    /// PER ε of `p = (|δ| + ε)^α`.
    pub per_eps: f64,
    /// Importance-sampling exponent β at the first learner step (0: no IS weights).
    pub per_beta_start: f64,
    /// Learner steps over which β rises linearly to 1 (0: β stays at `per_beta_start`).
    pub per_beta_steps: u64,
    /// Loss on the taken action's Q value.
    pub loss: QLossConfig,
    /// Target network updates.
    pub target_update: TargetUpdate,
    /// Exploration.
    pub epsilon: EpsilonConfig,
}

/// Settings of the policy-gradient family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PgConfig {
    /// A2C/A3C: env steps per rollout (per env); 0 means whole episodes.
    pub rollout_len: usize,
    /// Entropy bonus β.
    pub entropy_coef: f32,
    /// Weight of the value loss (actor-critic, REINFORCE with baseline).
    pub value_coef: f32,
    /// GAE λ of A2C, A3C and PPO, and V-trace's λ (the traces' factor) of IMPALA (1: n-step
    /// returns).
    pub gae_lambda: f32,
    /// Standardise advantages over each update's batch.
    pub normalize_advantages: bool,
    /// REINFORCE: episodes each actor runs per update.
    pub episodes_per_update: usize,
    /// REINFORCE: standardise the returns of each episode (the chapter's code).
    pub standardize_returns: bool,
    /// REINFORCE: steps per learner step, the update's steps shuffled and split (0: one learner
    /// step on all of them).
    pub batch_size: usize,
    /// REINFORCE: subtract a learned state value (adds a value head).
    pub baseline: bool,
}

/// PPO's settings, on top of `pg` (rollouts, GAE λ, entropy and value weights, advantage
/// normalisation, which it shares with A2C).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// ε of the clipped surrogate: the probability ratio is clipped to [1 - ε, 1 + ε].
    pub clip: f32,
    /// Passes over each round's rollouts.
    pub epochs: usize,
    /// Transitions per learner step (each pass is shuffled and split into batches of this
    /// many; the last may be smaller).
    pub batch_size: usize,
    /// Clip each value's change to ±this around the value before the update (absent: a plain
    /// squared error).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_clip: Option<f32>,
    /// Stop a round's passes early once a pass's mean approximate KL divergence from the
    /// acting policy exceeds this (absent: every pass runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_kl: Option<f32>,
    /// ε falls with the learning rate (`optim.lr_decay`'s schedule, which counts Adam steps:
    /// `epochs` × the batches of a round per round, where the params version counts rounds).
    pub anneal_clip: bool,
}

/// IMPALA's settings, on top of `pg` (trajectories of `pg.rollout_len` steps per env, V-trace's
/// λ in `pg.gae_lambda`, entropy and value weights, advantage normalisation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpalaConfig {
    /// ρ̄: the importance weight π/μ in the value targets' TD errors and in the policy gradient
    /// is truncated at this (the fixed point of V-trace is the value of a policy between μ and
    /// π, nearer π the larger ρ̄ is). At least `c_bar`.
    pub rho_bar: f32,
    /// c̄: the importance weight in the traces (how far a TD error reaches back) is truncated at
    /// this.
    pub c_bar: f32,
    /// Trajectories per learner step, from whichever actors they came from, in arrival order.
    pub batch_trajectories: usize,
}

/// What SAC's and TD3's sections both say of their replay table and its pace
/// ([`Config::off_policy_replay`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffPolicyReplay {
    /// The section it comes from (`sac` or `td3`), for messages.
    pub section: &'static str,
    /// Transitions the table holds.
    pub capacity: usize,
    /// Transitions per learner step.
    pub batch_size: usize,
    /// Transitions in the table before the first learner step, and each actor's random steps.
    pub learning_starts: usize,
    /// Learner steps per env step.
    pub updates_per_step: f64,
}

/// SAC's settings (the rest is shared: `gamma`, `optim.*` for its three optimisers,
/// `network.*` for the actor and the critics' widths).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SacConfig {
    /// τ: the target critics move this fraction of the way to the critics after every learner
    /// step.
    pub tau: f32,
    /// The temperature α at the start (it is learned from there).
    pub init_alpha: f32,
    /// The entropy the temperature steers the policy toward; absent: −dim(A), the paper's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_entropy: Option<f32>,
    /// Transitions the replay table holds (the oldest overwritten first).
    pub replay_capacity: usize,
    /// Transitions per learner step.
    pub batch_size: usize,
    /// Transitions in the table before the first learner step, and each actor's env steps of
    /// uniform random actions before it acts on its policy (with k actors, k times as many
    /// random steps in all).
    pub learning_starts: usize,
    /// Learner steps per env step (Stable-Baselines3's `gradient_steps / train_freq`).
    pub updates_per_step: f64,
}

impl Default for SacConfig {
    /// Stable-Baselines3's defaults (`tau` 0.005, `ent_coef = "auto"` from 1, a million
    /// transitions, batches of 256, 100 random steps, one update per env step).
    fn default() -> Self {
        Self {
            tau: 0.005,
            init_alpha: 1.0,
            target_entropy: None,
            replay_capacity: 1_000_000,
            batch_size: 256,
            learning_starts: 100,
            updates_per_step: 1.0,
        }
    }
}

/// TD3's settings (the rest is shared as SAC's is: `gamma`, `optim.*` for its two optimisers,
/// `network.*`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Td3Config {
    /// τ: the targets (critics and actor) move this fraction of the way after each actor step.
    pub tau: f32,
    /// Critic steps per actor step (and target update).
    pub policy_delay: usize,
    /// σ of the Gaussian noise on the target actor's actions (in the policy's (−1, 1)).
    pub target_noise: f32,
    /// That noise is clipped to ± this.
    pub target_noise_clip: f32,
    /// σ of the Gaussian noise the actors add to their actions (in (−1, 1)).
    pub exploration_noise: f32,
    /// Transitions the replay table holds (the oldest overwritten first).
    pub replay_capacity: usize,
    /// Transitions per learner step.
    pub batch_size: usize,
    /// Transitions in the table before the first learner step, and each actor's env steps of
    /// uniform random actions before it acts on its policy.
    pub learning_starts: usize,
    /// Learner (critic) steps per env step.
    pub updates_per_step: f64,
}

impl Default for Td3Config {
    /// Stable-Baselines3's defaults (τ 0.005, a policy delay of 2, target noise 0.2 clipped at
    /// 0.5, a million transitions, batches of 256, 100 random steps, one update per env step),
    /// with RL Zoo's exploration noise of 0.1.
    fn default() -> Self {
        Self {
            tau: 0.005,
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            exploration_noise: 0.1,
            replay_capacity: 1_000_000,
            batch_size: 256,
            learning_starts: 100,
            updates_per_step: 1.0,
        }
    }
}

impl Config {
    /// The optimiser settings as `nn` wants them.
    pub fn adam(&self) -> AdamConfig {
        AdamConfig {
            lr: self.optim.lr,
            beta1: self.optim.beta1,
            beta2: self.optim.beta2,
            eps: self.optim.eps,
            max_grad_norm: self.optim.max_grad_norm,
            lr_decay: self.optim.lr_decay.map(|d| nn::LrDecay {
                final_fraction: d.final_fraction,
                steps: d.learner_steps,
            }),
        }
    }

    /// The network this config describes.
    pub fn net_spec(&self) -> NetSpec {
        let n = &self.network;
        let n_actions = self.env.n_actions();
        let trunk = vec![self.hidden; n.trunk_layers];
        let head_hidden = vec![self.hidden; n.head_layers];
        let heads = if self.algo == Algo::Td3 {
            vec![HeadSpec {
                kind: HeadKind::Deterministic {
                    dim: self.action_dim(),
                },
                hidden: head_hidden,
                init: n.init,
            }]
        } else if self.algo == Algo::Sac {
            // The actor: a Gaussian whose log σ comes from the state, over the box's components.
            vec![HeadSpec {
                kind: HeadKind::Gaussian {
                    dim: self.action_dim(),
                    std: nn::GaussianStd::FromState,
                },
                hidden: head_hidden,
                init: n.init,
            }]
        } else if self.algo.is_value_based() {
            let kind = if self.dqn.dueling {
                HeadKind::DuelingQ { n_actions }
            } else {
                HeadKind::Q { n_actions }
            };
            vec![HeadSpec {
                kind,
                hidden: head_hidden,
                init: n.init,
            }]
        } else {
            // A softmax over discrete actions, or a Gaussian over a box's components whose log σ
            // is a parameter of its own (A2C's and PPO's on a box env).
            let kind = match self.env.action_space() {
                envs::ActionSpace::Discrete(_) => HeadKind::Policy { n_actions },
                envs::ActionSpace::Box(b) => HeadKind::Gaussian {
                    dim: b.dim(),
                    std: nn::GaussianStd::Free,
                },
            };
            let mut heads = vec![HeadSpec {
                kind,
                hidden: head_hidden.clone(),
                init: n.init,
            }];
            if self.has_value_head() {
                heads.push(HeadSpec {
                    kind: HeadKind::Value,
                    hidden: head_hidden,
                    init: n.value_init,
                });
            }
            heads
        };
        NetSpec {
            n_inputs: self.env.obs_dim(),
            trunk,
            trunk_init: n.init,
            heads,
            input_norm: match n.obs_norm {
                ObsNorm::None => None,
                ObsNorm::Bounds => {
                    InputNorm::from_bounds(self.env.obs_dim(), self.env.obs_bounds())
                }
            },
        }
    }

    /// The replay table, rate limiter and rollouts of a replay run: the DQN family's `dqn.*`;
    /// SAC's and TD3's section, whose actors send one step of every env at a time
    /// (`learning_starts` inserts before the first learner step, `updates_per_step × batch_size`
    /// samples per insert). For the other families, what `dqn.*` says (they use no replay).
    pub fn replay(&self) -> crate::replay::ReplaySettings {
        use crate::replay::{Prioritization, RateLimiter, ReplaySettings};
        let d = &self.dqn;
        match self.off_policy_replay() {
            Some(r) => ReplaySettings {
                capacity: r.capacity,
                batch_size: r.batch_size,
                limiter: RateLimiter {
                    min_size: r.learning_starts as u64,
                    samples_per_insert: r.updates_per_step * r.batch_size as f64,
                    batch_size: r.batch_size as u64,
                },
                prioritization: None,
                per_beta: (0.0, 0),
                rollout_len: 1,
                n_step: 1,
            },
            None => ReplaySettings {
                capacity: d.replay_capacity,
                batch_size: d.batch_size,
                limiter: RateLimiter {
                    min_size: d.min_size as u64,
                    samples_per_insert: d.samples_per_insert,
                    batch_size: d.batch_size as u64,
                },
                prioritization: d.prioritized.then_some(Prioritization {
                    alpha: d.per_alpha,
                    eps: d.per_eps,
                }),
                per_beta: (d.per_beta_start, d.per_beta_steps),
                rollout_len: d.rollout_len,
                n_step: d.n_step,
            },
        }
    }

    /// The replay settings of SAC's or TD3's section (`None` for every other algorithm, and for
    /// a config with neither section, which validation refuses for them).
    pub fn off_policy_replay(&self) -> Option<OffPolicyReplay> {
        match (self.algo, self.sac, self.td3) {
            (Algo::Sac, Some(s), _) => Some(OffPolicyReplay {
                section: "sac",
                capacity: s.replay_capacity,
                batch_size: s.batch_size,
                learning_starts: s.learning_starts,
                updates_per_step: s.updates_per_step,
            }),
            (Algo::Td3, _, Some(t)) => Some(OffPolicyReplay {
                section: "td3",
                capacity: t.replay_capacity,
                batch_size: t.batch_size,
                learning_starts: t.learning_starts,
                updates_per_step: t.updates_per_step,
            }),
            _ => None,
        }
    }

    /// Components of the env's box actions (0 for a discrete env).
    pub fn action_dim(&self) -> usize {
        match self.env.action_space() {
            envs::ActionSpace::Box(b) => b.dim(),
            envs::ActionSpace::Discrete(_) => 0,
        }
    }

    /// SAC's and TD3's twin critics `Q₁, Q₂(s, a)`: no shared layer, each a value head with
    /// `network.trunk_layers + network.head_layers` hidden layers of `hidden` over the
    /// observation followed by the action (the observation behind the run's input map, the
    /// action as it is, in (−1, 1)); `None` for every other algorithm.
    pub fn critic_spec(&self) -> Option<NetSpec> {
        if !Algo::CONTINUOUS.contains(&self.algo) {
            return None;
        }
        let n = &self.network;
        let width = self.env.obs_dim() + self.action_dim();
        let q = HeadSpec {
            kind: HeadKind::Value,
            hidden: vec![self.hidden; n.trunk_layers + n.head_layers],
            init: n.value_init,
        };
        Some(NetSpec {
            n_inputs: width,
            trunk: vec![],
            trunk_init: n.init,
            heads: vec![q.clone(), q],
            input_norm: match n.obs_norm {
                ObsNorm::None => None,
                ObsNorm::Bounds => InputNorm::from_bounds(width, self.env.obs_bounds()),
            },
        })
    }

    /// Actor-critic (PPO and IMPALA too), or REINFORCE with a baseline.
    pub fn has_value_head(&self) -> bool {
        match self.algo {
            Algo::A2c | Algo::A3c | Algo::Ppo | Algo::Impala => true,
            Algo::Reinforce => self.pg.baseline,
            _ => false,
        }
    }

    /// A stable 64-bit hash of the whole resolved config: two processes of one run agree on it,
    /// and a message or checkpoint from another config is refused by it.
    pub fn config_hash(&self) -> u64 {
        self.hash_of_text()
    }

    /// The hash of the config with the seed left out: two runs with the same one differ only in
    /// their seed (the seeds of one experiment).
    pub fn setup_hash(&self) -> u64 {
        Config {
            seed: 0,
            ..self.clone()
        }
        .hash_of_text()
    }

    /// The hash of the config with the episode budget left out: what a checkpoint belongs to, so
    /// that a run resumed with a new budget (`train --resume --episodes N`) keeps its checkpoint.
    pub fn budget_free_hash(&self) -> u64 {
        Config {
            episodes: 0,
            ..self.clone()
        }
        .hash_of_text()
    }

    fn hash_of_text(&self) -> u64 {
        // serde_json writes fields in declaration order and floats in shortest round-trip form,
        // so equal configs give equal text.
        use std::hash::Hasher as _;
        let text = serde_json::to_string(self).unwrap_or_default();
        let mut hasher = fnv::FnvHasher::default();
        hasher.write(text.as_bytes());
        hasher.finish()
    }
}
