//! What the algorithms of a box env share: the actor that steps a batch of envs (SAC's and TD3's
//! in the policy's space (−1, 1), scaled to the env's box; A2C's and PPO's Gaussian sample in the
//! env's own units, clipped to the box), standard normal draws, the policy's mode.

use envs::{ActionSpace, BoxSpace, Continuous, EnvBatch};
use nn::{Network, Workspace, gaussian, loss};
use rand::{Rng, RngExt};
use rand_pcg::Pcg64Mcg;

use crate::actor::{Actor, Life, StepRecord};
use crate::off_policy_state::AdamMoments;
use crate::seeds::{self, Stream};
use crate::transition::{EpisodeStats, Transition};
use crate::valid_config::ValidConfig;

/// A standard normal draw (Box–Muller on two uniform draws, in float64).
pub fn standard_normal(rng: &mut impl Rng) -> f32 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// The box of a SAC or TD3 run's env (validation admits them only on a box env).
pub(crate) fn box_space(config: &ValidConfig) -> BoxSpace {
    match config.env.action_space() {
        ActionSpace::Box(b) => b,
        // Validation refuses SAC and TD3 on a discrete env; an empty box acts on nothing.
        ActionSpace::Discrete(_) => BoxSpace {
            low: &[],
            high: &[],
        },
    }
}

/// `a` in (−1, 1) scaled to `[low, high]`, per component.
pub fn to_env_action(space: &BoxSpace, a: &[f32], out: &mut [f32]) {
    for (k, (o, &x)) in out.iter_mut().zip(a).enumerate() {
        let (low, high) = (space.low[k], space.high[k]);
        *o = (low + (x + 1.0) * 0.5 * (high - low)).clamp(low, high);
    }
}

/// The greedy action in the env's units of one sample's policy head output `out` (a head of
/// `kind`): a Gaussian whose log σ is a free parameter (A2C's and PPO's) acts with its mean
/// clipped to the box; SAC's Gaussian and TD3's deterministic head with the tanh of it, scaled
/// to the box.
pub fn greedy_action(kind: nn::HeadKind, out: &[f32], space: &BoxSpace, action: &mut [f32]) {
    match kind {
        nn::HeadKind::Gaussian {
            std: nn::GaussianStd::Free,
            ..
        } => clip_to_box(space, &out[..action.len()], action),
        _ => {
            let mut squashed = [0.0; envs::MAX_ACTION_DIM];
            let squashed = &mut squashed[..action.len()];
            deterministic_action(out, squashed);
            to_env_action(space, squashed, action);
        }
    }
}

/// `a` (in the env's units) clipped to `[low, high]`, per component.
pub fn clip_to_box(space: &BoxSpace, a: &[f32], out: &mut [f32]) {
    for (k, (o, &x)) in out.iter_mut().zip(a).enumerate() {
        *o = x.clamp(space.low[k], space.high[k]);
    }
}

/// The deterministic action of one sample's head output: `tanh` of its first `dim` values — a
/// Gaussian's mode `tanh(μ)`, a deterministic head's action — in (−1, 1).
pub fn deterministic_action(out: &[f32], action: &mut [f32]) {
    for (a, &mean) in action.iter_mut().zip(out) {
        *a = mean.tanh();
    }
}

/// How a continuous actor explores around its policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exploration {
    /// SAC: a sample of the tanh-squashed Gaussian.
    Squashed,
    /// TD3: the deterministic action plus Gaussian noise of this σ, clipped to (−1, 1).
    Noise(f32),
    /// A2C and PPO: a sample `μ + σ·ξ` of the diagonal Gaussian, in the env's units. The
    /// transition keeps the sample and its log-probability (what the policy gradient needs); the
    /// env steps with it clipped to the box (Stable-Baselines3's way).
    Gaussian,
}

/// An actor of a box env's run (SAC, TD3, and A2C's or PPO's Gaussian policy): its envs, the
/// actor network with its params, its own random stream. Before `learning_starts` env steps of
/// its own (SAC's and TD3's) it acts uniformly at random, as Stable-Baselines3's warm-up does.
#[derive(Debug, Clone)]
pub struct ContinuousActor {
    actor_idx: usize,
    envs: EnvBatch,
    space: BoxSpace,
    obs_dim: usize,
    dim: usize,
    net: Network,
    ws: Workspace,
    params: Vec<f32>,
    params_version: u64,
    rng: Pcg64Mcg,
    env_steps: u64,
    failure_reward: Option<f32>,
    learning_starts: u64,
    exploration: Exploration,
    noise: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    env_actions: Vec<f32>,
    obs_before: Vec<f32>,
}

impl ContinuousActor {
    /// Actor `actor_idx` of a run, acting with `initial_params` (version 0).
    pub fn new(config: &ValidConfig, actor_idx: usize, initial_params: &[f32]) -> Self {
        Self::in_life(config, actor_idx, initial_params, Life::default())
    }

    /// Actor `actor_idx` in `life`, acting with `initial_params` (version 0).
    pub fn in_life(
        config: &ValidConfig,
        actor_idx: usize,
        initial_params: &[f32],
        life: Life,
    ) -> Self {
        let n_envs = config.envs_per_actor;
        let stream = life.stream_index(actor_idx);
        let space = box_space(config);
        let dim = space.dim();
        let net = config.network().clone();
        Self {
            actor_idx,
            envs: config
                .env
                .batch(n_envs, seeds::env_seed(config.seed, stream)),
            space,
            obs_dim: config.env.obs_dim(),
            dim,
            ws: net.workspace(n_envs),
            net,
            params: initial_params.to_vec(),
            params_version: 0,
            rng: seeds::rng(config.seed, Stream::Actor, stream),
            env_steps: 0,
            failure_reward: config.failure_reward,
            learning_starts: config
                .off_policy_replay()
                .map_or(0, |r| r.learning_starts as u64),
            exploration: match (config.algo, config.td3) {
                (crate::Algo::Sac, _) => Exploration::Squashed,
                (crate::Algo::Td3, Some(t)) => Exploration::Noise(t.exploration_noise),
                _ => Exploration::Gaussian,
            },
            noise: vec![0.0; n_envs * dim],
            actions: vec![0.0; n_envs * dim],
            log_probs: vec![0.0; n_envs],
            env_actions: vec![0.0; n_envs * dim],
            obs_before: vec![0.0; n_envs * config.env.obs_dim()],
        }
    }

    /// Acts with `params` from now on.
    pub fn set_params(&mut self, params: &[f32], version: u64) {
        self.params.copy_from_slice(params);
        self.params_version = version;
    }

    /// The version of the params it acts with.
    pub fn params_version(&self) -> u64 {
        self.params_version
    }

    /// Env steps this actor took.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// One step of every env: a transition per env into `out` (its action in (−1, 1); A2C's and
    /// PPO's: the Gaussian's sample, unclipped) and the stats of every episode that ended into
    /// `episodes`.
    pub fn step(
        &mut self,
        out: &mut Vec<Transition<Continuous>>,
        episodes: &mut Vec<EpisodeStats>,
    ) {
        let n = self.envs.len();
        if self.env_steps < self.learning_starts {
            for a in &mut self.actions {
                *a = self.rng.random::<f32>() * 2.0 - 1.0;
            }
            self.log_probs.fill(0.0);
        } else {
            self.net
                .forward(&self.params, self.envs.obs(), n, &mut self.ws);
            for z in &mut self.noise {
                *z = standard_normal(&mut self.rng);
            }
            match self.exploration {
                Exploration::Squashed => gaussian::squashed_sample(
                    self.ws.output(0),
                    self.dim,
                    &self.noise,
                    &mut self.actions,
                    &mut self.log_probs,
                ),
                Exploration::Noise(sigma) => {
                    let out = self.ws.output(0);
                    for (i, a) in self.actions.iter_mut().enumerate() {
                        *a = (out[i].tanh() + sigma * self.noise[i]).clamp(-1.0, 1.0);
                    }
                    // A deterministic policy's: no log-probability.
                    self.log_probs.fill(0.0);
                }
                Exploration::Gaussian => {
                    let (out, dim) = (self.ws.output(0), self.dim);
                    for e in 0..n {
                        let o = &out[e * 2 * dim..(e + 1) * 2 * dim];
                        let a = &mut self.actions[e * dim..(e + 1) * dim];
                        for k in 0..dim {
                            a[k] = o[k] + o[dim + k].exp() * self.noise[e * dim + k];
                        }
                        self.log_probs[e] = gaussian::log_prob(o, a);
                    }
                }
            }
        }
        for (a, e) in self
            .actions
            .chunks_exact(self.dim)
            .zip(self.env_actions.chunks_exact_mut(self.dim))
        {
            match self.exploration {
                Exploration::Gaussian => clip_to_box(&self.space, a, e),
                Exploration::Squashed | Exploration::Noise(_) => to_env_action(&self.space, a, e),
            }
        }
        self.obs_before.copy_from_slice(self.envs.obs());
        self.envs.step(envs::Actions::Continuous(&self.env_actions));
        self.env_steps += n as u64;
        let record = StepRecord {
            envs: &self.envs,
            obs_before: &self.obs_before,
            obs_dim: self.obs_dim,
            failure_reward: self.failure_reward,
            actor_idx: self.actor_idx,
            params_version: self.params_version,
        };
        for e in 0..n {
            let action = Continuous::new(&self.actions[e * self.dim..(e + 1) * self.dim]);
            out.push(record.transition(e, action, self.log_probs[e]));
        }
        record.finished(episodes);
    }
}

impl Actor for ContinuousActor {
    type Action = Continuous;

    fn in_life(config: &ValidConfig, actor_idx: usize, initial_params: &[f32], life: Life) -> Self {
        ContinuousActor::in_life(config, actor_idx, initial_params, life)
    }

    fn step(&mut self, out: &mut Vec<Transition<Continuous>>, episodes: &mut Vec<EpisodeStats>) {
        ContinuousActor::step(self, out, episodes);
    }

    fn set_params(&mut self, params: &[f32], version: u64) {
        ContinuousActor::set_params(self, params, version);
    }

    fn params_version(&self) -> u64 {
        self.params_version
    }

    fn n_envs(&self) -> usize {
        self.envs.len()
    }

    fn env_steps(&self) -> u64 {
        self.env_steps
    }

    fn params(&self) -> &[f32] {
        &self.params
    }
}

/// SAC's and TD3's twin critics `Q₁, Q₂(s, a)` with their Polyak targets and their Adam: one
/// network, no shared layer, two value heads over the observation followed by the action (in
/// (−1, 1)), one sample per column.
#[derive(Debug, Clone)]
pub struct TwinCritics {
    net: Network,
    params: Vec<f32>,
    target: Vec<f32>,
    adam: nn::Adam,
    ws: Workspace,
    ws_target: Workspace,
    grads: Vec<f32>,
    input: Vec<f32>,
    obs_dim: usize,
    dim: usize,
}

impl TwinCritics {
    /// The critics of `config`'s run, from its `Init` stream after the actor's, their targets
    /// equal to them; `adam`: the actor's, whose settings they share.
    pub fn new(config: &ValidConfig, adam: &nn::Adam, batch: usize) -> Self {
        let net = config
            .critic()
            .cloned()
            .unwrap_or_else(|| config.network().clone());
        let params = net.init_params(&mut seeds::rng(config.seed, Stream::Init, 1));
        let dim = box_space(config).dim();
        Self {
            adam: adam.fresh_like(net.n_params()),
            ws: net.workspace(batch),
            ws_target: net.workspace(batch),
            grads: vec![0.0; net.n_params()],
            input: Vec::with_capacity(batch * (config.env.obs_dim() + dim)),
            obs_dim: config.env.obs_dim(),
            dim,
            target: params.clone(),
            params,
            net,
        }
    }

    /// `[obs, action]` per sample into the critics' input.
    fn set_input(&mut self, obs: &[f32], actions: &[f32], n: usize) {
        self.input.clear();
        for i in 0..n {
            self.input
                .extend_from_slice(&obs[i * self.obs_dim..(i + 1) * self.obs_dim]);
            self.input
                .extend_from_slice(&actions[i * self.dim..(i + 1) * self.dim]);
        }
    }

    /// The target critics' `min(Q̄₁, Q̄₂)(s, a)` per sample into `out`.
    pub fn target_min(&mut self, obs: &[f32], actions: &[f32], n: usize, out: &mut [f32]) {
        self.set_input(obs, actions, n);
        self.net
            .forward(&self.target, &self.input, n, &mut self.ws_target);
        for (i, o) in out[..n].iter_mut().enumerate() {
            *o = self.ws_target.output(0)[i].min(self.ws_target.output(1)[i]);
        }
    }

    /// One Adam step of both critics toward `targets`: `coef · Σ_k mean (Q_k(s, a) − y)²`
    /// (SAC's `coef` ½, TD3's 1). Returns the loss and the mean of `Q₁(s, a)`.
    pub fn regress(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        targets: &[f32],
        coef: f32,
    ) -> (f32, f32) {
        let n = targets.len();
        self.set_input(obs, actions, n);
        self.net.forward(&self.params, &self.input, n, &mut self.ws);
        let mean_q = self.ws.output(0).iter().sum::<f32>() / n as f32;
        let mut loss = 0.0;
        for head in 0..2 {
            let (out, d_out) = self.ws.output_and_grad_mut(head);
            loss += loss::value_regression(out, targets, coef, d_out);
        }
        self.net
            .backward(&self.params, &mut self.ws, &mut self.grads);
        self.adam.step(&mut self.params, &self.grads);
        (loss, mean_q)
    }

    /// `Q(s, a)` of each sample — the smaller of the two (`pessimistic`: SAC) or the first
    /// (TD3) — into `q`, and the gradient of `−mean Q` in the actions into `d_actions`
    /// (`dim` per sample): what an actor's loss through the critics needs.
    pub fn action_gradient(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        pessimistic: bool,
        q: &mut [f32],
        d_actions: &mut [f32],
    ) {
        let n = q.len();
        self.set_input(obs, actions, n);
        self.net.forward(&self.params, &self.input, n, &mut self.ws);
        let inv_n = 1.0 / n as f32;
        for (i, qi) in q.iter_mut().enumerate() {
            let (q1, q2) = (self.ws.output(0)[i], self.ws.output(1)[i]);
            let head = usize::from(pessimistic && q2 < q1);
            *qi = if head == 1 { q2 } else { q1 };
            self.ws.output_grad_mut(head)[i] = -inv_n;
        }
        self.net
            .backward_to_input(&self.params, &mut self.ws, &mut self.grads);
        let width = self.obs_dim + self.dim;
        let input_grad = self.ws.input_grad();
        for i in 0..n {
            let from = i * width + self.obs_dim;
            d_actions[i * self.dim..(i + 1) * self.dim]
                .copy_from_slice(&input_grad[from..from + self.dim]);
        }
    }

    /// A checkpoint's state of a learner over these critics, with TD3's target actor or SAC's
    /// temperature.
    pub fn state(
        &self,
        actor_target: Option<Vec<f32>>,
        temperature: Option<(f32, AdamMoments)>,
    ) -> crate::off_policy_state::OffPolicyState {
        crate::off_policy_state::OffPolicyState {
            critics: self.params.clone(),
            critics_target: self.target.clone(),
            critics_adam: AdamMoments::of(&self.adam),
            actor_target,
            temperature,
        }
    }

    /// Goes on from a checkpoint's `state` (checked: of the critics' size).
    pub fn restore(&mut self, state: &crate::off_policy_state::OffPolicyState) {
        self.params.copy_from_slice(&state.critics);
        self.target.copy_from_slice(&state.critics_target);
        state.critics_adam.restore_into(&mut self.adam);
    }

    /// The targets move: `Q̄ ← (1 − τ) Q̄ + τ Q`.
    pub fn update_targets(&mut self, tau: f32) {
        polyak(&mut self.target, &self.params, tau);
    }
}

/// `target ← (1 − τ)·target + τ·params`.
pub fn polyak(target: &mut [f32], params: &[f32], tau: f32) {
    for (t, &p) in target.iter_mut().zip(params) {
        *t += tau * (p - *t);
    }
}

/// Runs `steps` learner steps (`step`: one, returning its critic loss) on batches of 64 of the
/// one-step problem ([`one_step_batch`]) and asserts the critics' loss fell tenfold; returns the
/// stream, for fresh states.
#[cfg(test)]
pub(crate) fn learn_one_step_problem(
    steps: usize,
    mut step: impl FnMut(&crate::replay::SampledBatch<Continuous>) -> f32,
) -> Pcg64Mcg {
    let mut rng = seeds::rng(3, Stream::Replay, 0);
    let mut batch = crate::replay::SampledBatch::default();
    let mut first = None;
    let mut last = 0.0;
    for _ in 0..steps {
        one_step_batch(&mut rng, 64, &mut batch);
        last = step(&batch);
        first.get_or_insert(last);
    }
    let first = first.unwrap_or(0.0);
    assert!(
        last < first / 10.0,
        "the critics fit the rewards: {first} then {last}"
    );
    rng
}

/// Asserts that the policy `params` of `config` acts within 0.15 of the one-step problem's best
/// action, 0.5, on 8 fresh states.
#[cfg(test)]
pub(crate) fn assert_acts_near_half(config: &ValidConfig, params: &[f32], rng: &mut Pcg64Mcg) {
    let net = config.network();
    let mut ws = net.workspace(8);
    let obs: Vec<f32> = (0..24).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
    net.forward(params, &obs, 8, &mut ws);
    let width = ws.output(0).len() / 8;
    for i in 0..8 {
        let mut action = [0.0];
        deterministic_action(&ws.output(0)[i * width..(i + 1) * width], &mut action);
        assert!(
            (action[0] - 0.5).abs() < 0.15,
            "state {i}: action {}",
            action[0]
        );
    }
}

/// A batch of the one-step problem the learners' tests solve: random states, random actions in
/// (−1, 1), the reward `−(a − 0.5)²`, every step terminal — the best action is 0.5 everywhere.
#[cfg(test)]
pub(crate) fn one_step_batch(
    rng: &mut impl Rng,
    n: usize,
    batch: &mut crate::replay::SampledBatch<Continuous>,
) {
    batch.clear();
    for _ in 0..n {
        let obs: Vec<f32> = (0..3).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        let a = rng.random::<f32>() * 2.0 - 1.0;
        let t = Transition {
            obs: envs::Observation::new(&obs),
            action: Continuous::new(&[a]),
            log_prob: 0.0,
            reward: -(a - 0.5) * (a - 0.5),
            discount: 0.0,
            next_obs: envs::Observation::new(&obs),
            episode_end: true,
        };
        batch.push(
            crate::replay::SampleKey {
                slot: 0,
                insertion: 0,
            },
            &t,
            1.0,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_scale_to_the_box_and_the_mode_is_tanh_of_the_mean() {
        let torque = BoxSpace {
            low: &[-2.0],
            high: &[2.0],
        };
        let mut out = [0.0];
        for (a, want) in [(-1.0, -2.0), (0.0, 0.0), (0.5, 1.0), (1.0, 2.0)] {
            to_env_action(&torque, &[a], &mut out);
            assert_eq!(out[0], want);
        }
        let mut mode = [0.0; 2];
        deterministic_action(&[0.3, -5.0, 1.0, 1.0], &mut mode);
        assert_eq!(mode, [0.3f32.tanh(), (-5.0f32).tanh()]);
    }

    #[test]
    fn normal_draws_have_mean_zero_and_variance_one() {
        let mut rng = seeds::rng(7, Stream::Actor, 0);
        let draws: Vec<f64> = (0..20_000)
            .map(|_| f64::from(standard_normal(&mut rng)))
            .collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let var = draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / draws.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }

    #[test]
    fn the_critics_target_is_the_smaller_head_and_targets_move_by_tau() {
        let config = ValidConfig::new(crate::presets::preset_for(
            envs::EnvKind::Pendulum,
            crate::Algo::Sac,
            crate::Preset::Tuned,
            16,
        ))
        .expect("valid");
        let mut critics = TwinCritics::new(&config, &config.fresh_adam(), 4);
        let obs = [0.1, 0.2, 0.3, -0.1, 0.5, 0.9, 0.0, 0.0, -1.0, 0.4, 0.4, 0.4];
        let actions = [0.5, -0.5, 0.9, 0.0];
        let mut min = [0.0; 4];
        critics.target_min(&obs, &actions, 4, &mut min);
        // By hand: the targets equal the critics at the start.
        let mut ws = critics.net.workspace(4);
        critics.set_input(&obs, &actions, 4);
        critics
            .net
            .forward(&critics.params, &critics.input, 4, &mut ws);
        for (i, m) in min.iter().enumerate() {
            assert_eq!(*m, ws.output(0)[i].min(ws.output(1)[i]));
        }
        let (mut target, params) = (vec![1.0, 2.0], [3.0, -2.0]);
        polyak(&mut target, &params, 0.25);
        assert_eq!(target, [1.5, 1.0]);
    }
}
